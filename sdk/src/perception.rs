//! Living with honest perception.
//!
//! A program's keypoints are what a detector reports from the cameras, nothing more: an item
//! exists only once a camera has seen it (items are listed in first-seen order), a hidden item
//! keeps its last reported position marked not visible, and every reported position carries a
//! few millimetres of fresh noise per step. So a program must not name an item before it is seen
//! (the host refuses a constraint or check on a keypoint that does not exist), must search for
//! what it has not seen yet, and does best to remember positions as averages over sightings:
//!
//! - [`Memory::track_fixture`]: a fixture (a container, the button, a pad) does not move, so the
//!   mean of its sightings (up to [`FIXTURE_SAMPLES`]) is its position, its noise shrinking with
//!   every sighting; bound as `at <name>`, read back with [`Memory::fixture`];
//! - [`Memory::track_resting`]: an object lying still (visible, not in the gripper) is averaged
//!   the same way into `seen <name>` (the binding [`Memory::seen`] and [`Memory::locate`] read);
//!   a sighting far from the average means it was moved, and the average starts again there;
//! - [`over_opening`]: the end effector is over an open-top container's opening, where the wrist
//!   camera looks in (a search steers there and waits to see what is inside).

use crate::{Memory, Observation, Proprio, SEEN_PREFIX, Vec3};

/// Sightings averaged into a position before it is frozen: 32 sightings of ~5 mm noise per axis
/// give an estimate within about 1 mm.
pub const FIXTURE_SAMPLES: i64 = 32;

/// Prefix of the bindings [`Memory::track_fixture`] writes: `at button`.
pub const FIXTURE_PREFIX: &str = "at ";

fn mean_into(mean: Vec3, n: i64, sample: Vec3) -> Vec3 {
    let w = 1.0 / (n as f64 + 1.0);
    Vec3 {
        x: mean.x + (sample.x - mean.x) * w,
        y: mean.y + (sample.y - mean.y) * w,
        z: mean.z + (sample.z - mean.z) * w,
    }
}

impl Memory {
    /// Fold a sighting of the fixed item `name` into its averaged position `at <name>` (counter
    /// `sightings <name>`), while fewer than [`FIXTURE_SAMPLES`] are in; returns the estimate.
    /// Nothing is bound before the item is seen.
    pub fn track_fixture(&mut self, observation: &Observation, name: &str) -> Option<Vec3> {
        self.track_fixture_up_to(observation, name, FIXTURE_SAMPLES)
    }

    /// [`Memory::track_fixture`] with another cap on the sightings averaged: for a fixture whose
    /// position a judgment needs to better than [`FIXTURE_SAMPLES`]'s millimetre (the mean of `n`
    /// sightings of noise `s` per axis is off by about `s / sqrt(n)`); `i64::MAX` averages every
    /// sighting.
    pub fn track_fixture_up_to(
        &mut self,
        observation: &Observation,
        name: &str,
        samples: i64,
    ) -> Option<Vec3> {
        let binding = format!("{FIXTURE_PREFIX}{name}");
        let counter = format!("sightings {name}");
        let n = self.counter(&counter);
        let current = self.point(&binding);
        if n < samples
            && let Some(k) = observation.keypoint(name)
            && k.visible
        {
            let mean = match current {
                Some(mean) if n > 0 => mean_into(mean, n, k.position),
                _ => k.position,
            };
            self.bind_point(&binding, mean);
            self.set_counter(&counter, n + 1);
            return Some(mean);
        }
        current
    }

    /// Where the fixed item `name` is: its averaged position when tracked, else where perception
    /// reports it now (`None` when it was never seen).
    pub fn fixture(&self, observation: &Observation, name: &str) -> Option<Vec3> {
        self.point(&format!("{FIXTURE_PREFIX}{name}"))
            .or_else(|| observation.position(name))
    }

    /// Fold a sighting of the movable object `name` into where it rests (`seen <name>`, counter
    /// `rest sightings <name>`) when it is visible and not in the gripper: the gripper at least
    /// [`crate::GRIPPER_RELEASED`] open, or the object further than `held_radius_m` from the end
    /// effector. A sighting further than `moved_m` from the average restarts it there (the object
    /// was moved). Returns where it rests, as far as this memory knows.
    pub fn track_resting(
        &mut self,
        observation: &Observation,
        name: &str,
        held_radius_m: f64,
        moved_m: f64,
    ) -> Option<Vec3> {
        let binding = format!("{SEEN_PREFIX}{name}");
        let counter = format!("rest sightings {name}");
        let current = self.point(&binding);
        let Some(k) = observation.keypoint(name).filter(|k| k.visible) else {
            return current;
        };
        let p = &observation.proprio;
        let free = p.gripper >= crate::GRIPPER_RELEASED
            || k.position.distance(&p.ee_position) > held_radius_m;
        if !free {
            return current;
        }
        let n = self.counter(&counter);
        let (mean, n) = match current {
            Some(mean) if n > 0 && mean.distance(&k.position) <= moved_m => {
                if n >= FIXTURE_SAMPLES {
                    return Some(mean);
                }
                (mean_into(mean, n, k.position), n + 1)
            }
            _ => (k.position, 1),
        };
        self.bind_point(&binding, mean);
        self.set_counter(&counter, n);
        Some(mean)
    }
}

/// Whether the end effector is over `opening` (a container's opening, its keypoint at rim
/// height): within `radius_m` of it in the table plane and no more than `max_above_m` above it.
/// From there a wrist camera pointing down along the tool looks in.
pub fn over_opening(proprio: &Proprio, opening: &Vec3, radius_m: f64, max_above_m: f64) -> bool {
    proprio.ee_position.distance_xy(opening) <= radius_m
        && proprio.ee_position.z <= opening.z + max_above_m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Keypoint, stage, vec3};

    fn observation(name: &str, p: Vec3, visible: bool, ee: Vec3, gripper: f64) -> Observation {
        Observation {
            step: 0,
            time_s: 0.0,
            proprio: Proprio {
                joints_rad: vec![0.0; 5],
                ee_position: ee,
                gripper,
            },
            keypoints: vec![Keypoint {
                name: name.into(),
                position: p,
                visible,
                confidence: 0.95,
            }],
            cue: None,
        }
    }

    #[test]
    fn fixtures_are_averaged_then_frozen() {
        let mut m = Memory::new([stage("a", "a")]);
        let far = vec3(0.2, 0.0, 0.2);
        let none = observation("plate", vec3(0.0, 0.0, 0.0), true, far, 1.0);
        assert_eq!(m.track_fixture(&none, "button"), None, "never seen");
        m.track_fixture(
            &observation("button", vec3(0.21, 0.0, 0.03), true, far, 1.0),
            "button",
        );
        let two = m
            .track_fixture(
                &observation("button", vec3(0.23, 0.0, 0.03), true, far, 1.0),
                "button",
            )
            .unwrap();
        assert!((two.x - 0.22).abs() < 1e-12);
        // A hidden report does not count.
        m.track_fixture(
            &observation("button", vec3(0.5, 0.0, 0.03), false, far, 1.0),
            "button",
        );
        assert_eq!(m.counter("sightings button"), 2);
        for _ in 0..100 {
            m.track_fixture(
                &observation("button", vec3(0.3, 0.0, 0.03), true, far, 1.0),
                "button",
            );
        }
        assert_eq!(m.counter("sightings button"), FIXTURE_SAMPLES);
        let obs = observation("button", vec3(0.9, 0.0, 0.03), true, far, 1.0);
        let frozen = m.fixture(&obs, "button").unwrap();
        assert!(frozen.x < 0.3 && frozen.x > 0.29);
        assert_eq!(m.fixture(&obs, "plate"), None);
    }

    #[test]
    fn a_fixture_can_be_averaged_over_more_sightings() {
        let mut m = Memory::new([stage("a", "a")]);
        let far = vec3(0.2, 0.0, 0.2);
        for i in 0..200 {
            let x = if i % 2 == 0 { 0.21 } else { 0.23 };
            m.track_fixture_up_to(
                &observation("button", vec3(x, 0.0, 0.03), true, far, 1.0),
                "button",
                100,
            );
        }
        assert_eq!(m.counter("sightings button"), 100);
        let mean = m
            .fixture(&observation("plate", far, true, far, 1.0), "button")
            .unwrap();
        assert!((mean.x - 0.22).abs() < 1e-9);
    }

    #[test]
    fn resting_objects_are_averaged_restarted_when_moved_and_not_tracked_in_the_gripper() {
        let mut m = Memory::new([stage("a", "a")]);
        let far = vec3(0.2, 0.0, 0.2);
        let at = |x: f64, ee: Vec3, g: f64| observation("butter", vec3(x, 0.1, 0.02), true, ee, g);
        m.track_resting(&at(0.20, far, 1.0), "butter", 0.035, 0.02);
        let mean = m
            .track_resting(&at(0.21, far, 0.0), "butter", 0.035, 0.02)
            .unwrap();
        assert!((mean.x - 0.205).abs() < 1e-12);
        assert_eq!(m.seen("butter"), Some(mean));
        // In the shut gripper: not at rest.
        let ee = vec3(0.25, 0.1, 0.03);
        m.track_resting(&at(0.25, ee, 0.1), "butter", 0.035, 0.02);
        assert_eq!(m.seen("butter"), Some(mean));
        // Let go elsewhere: the average starts again there.
        let moved = m
            .track_resting(&at(0.30, ee, 0.9), "butter", 0.035, 0.02)
            .unwrap();
        assert!((moved.x - 0.30).abs() < 1e-12);
        assert_eq!(m.counter("rest sightings butter"), 1);
    }

    #[test]
    fn over_an_opening() {
        let p = |x: f64, z: f64| Proprio {
            joints_rad: vec![0.0; 5],
            ee_position: vec3(x, 0.1, z),
            gripper: 1.0,
        };
        let opening = vec3(0.21, 0.1, 0.06);
        assert!(over_opening(&p(0.22, 0.12), &opening, 0.02, 0.08));
        assert!(!over_opening(&p(0.25, 0.12), &opening, 0.02, 0.08));
        assert!(!over_opening(&p(0.21, 0.2), &opening, 0.02, 0.08));
    }
}
