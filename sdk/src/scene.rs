//! The scene as a program reads it: keypoints by name, distances, a point above another, the
//! nearest of several keypoints, and the SO-101's wrist roll.

use crate::{Evidence, Keypoint, Observation, Proprio, Vec3};

impl Vec3 {
    /// This point moved up by `dz` metres.
    pub fn raised(self, dz: f64) -> Vec3 {
        Vec3 {
            z: self.z + dz,
            ..self
        }
    }

    /// Euclidean distance, metres.
    pub fn distance(&self, other: &Vec3) -> f64 {
        ((self.x - other.x).powi(2) + (self.y - other.y).powi(2) + (self.z - other.z).powi(2))
            .sqrt()
    }

    /// Distance in the table plane (x, y), metres.
    pub fn distance_xy(&self, other: &Vec3) -> f64 {
        ((self.x - other.x).powi(2) + (self.y - other.y).powi(2)).sqrt()
    }
}

impl Observation {
    /// The keypoint called `name`, visible or not.
    pub fn keypoint(&self, name: &str) -> Option<&Keypoint> {
        self.keypoints.iter().find(|k| k.name == name)
    }

    /// Where perception puts `name`: its position now when visible, else its last known position.
    pub fn position(&self, name: &str) -> Option<Vec3> {
        self.keypoint(name).map(|k| k.position)
    }

    /// Whether perception sees `name` in this frame.
    pub fn sees(&self, name: &str) -> bool {
        self.keypoint(name).is_some_and(|k| k.visible)
    }

    /// Whether the gripper is shut (at or below [`crate::GRIPPER_SHUT`]) with `object`'s keypoint
    /// visible within `radius_m` of the end effector: the object is in the gripper now.
    pub fn gripping(&self, object: &str, radius_m: f64) -> bool {
        self.proprio.gripper <= crate::GRIPPER_SHUT
            && self.keypoint(object).is_some_and(|k| {
                k.visible && k.position.distance(&self.proprio.ee_position) <= radius_m
            })
    }

    /// The names of every keypoint, in the host's order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.keypoints.iter().map(|k| k.name.as_str())
    }
}

impl Evidence {
    /// The latest proprioception sample of the window.
    pub fn latest(&self) -> Option<&Proprio> {
        self.proprio.last()
    }

    /// The keypoint called `name` in the latest grounding.
    pub fn keypoint(&self, name: &str) -> Option<&Keypoint> {
        self.keypoints.iter().find(|k| k.name == name)
    }

    /// Whether the VLM answered "done" in this query.
    pub fn vlm_done(&self) -> bool {
        self.vlm.as_ref().is_some_and(|v| v.done)
    }
}

/// Index of the SO-101's wrist roll in [`Proprio::joints_rad`] (shoulder_pan, shoulder_lift,
/// elbow_flex, wrist_flex, wrist_roll).
pub const WRIST_ROLL: usize = 4;

impl Proprio {
    /// The wrist roll, radians (0 when the arm reports fewer joints).
    pub fn wrist_roll(&self) -> f64 {
        self.joints_rad.get(WRIST_ROLL).copied().unwrap_or(0.0)
    }
}

/// The keypoint among those `accept` admits that lies nearest to `to` in the table plane.
pub fn nearest<'a>(
    keypoints: &'a [Keypoint],
    to: &Vec3,
    accept: impl Fn(&Keypoint) -> bool,
) -> Option<&'a Keypoint> {
    keypoints.iter().filter(|k| accept(k)).min_by(|a, b| {
        a.position
            .distance_xy(to)
            .total_cmp(&b.position.distance_xy(to))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vec3;

    fn kp(name: &str, x: f64, y: f64, visible: bool) -> Keypoint {
        Keypoint {
            name: name.into(),
            position: vec3(x, y, 0.0),
            visible,
            confidence: 1.0,
        }
    }

    #[test]
    fn points_and_distances() {
        let p = vec3(0.1, 0.2, 0.3);
        assert_eq!(p.raised(0.5), vec3(0.1, 0.2, 0.8));
        assert!((vec3(0.0, 0.0, 0.0).distance(&vec3(0.3, 0.4, 0.0)) - 0.5).abs() < 1e-12);
        assert!((vec3(0.0, 0.0, 9.0).distance_xy(&vec3(0.3, 0.4, 0.0)) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn observation_lookups_and_nearest() {
        let obs = Observation {
            step: 0,
            time_s: 0.0,
            proprio: Proprio {
                joints_rad: vec![0.0, 0.0, 0.0, 0.0, 1.25],
                ee_position: vec3(0.2, 0.0, 0.1),
                gripper: 1.0,
            },
            keypoints: vec![
                kp("pad 1", 0.18, 0.10, true),
                kp("pad 2", 0.19, 0.0, true),
                kp("butter", 0.2, 0.05, false),
            ],
            cue: None,
        };
        assert_eq!(obs.position("butter"), Some(vec3(0.2, 0.05, 0.0)));
        assert!(!obs.sees("butter") && obs.sees("pad 1") && !obs.sees("toaster"));
        assert_eq!(obs.names().count(), 3);
        assert_eq!(obs.proprio.wrist_roll(), 1.25);
        assert!(!obs.gripping("pad 2", 0.5), "the gripper is open");
        let mut shut = obs.clone();
        shut.proprio.gripper = 0.1;
        assert!(shut.gripping("pad 2", 0.11) && !shut.gripping("pad 2", 0.05));
        assert!(!shut.gripping("butter", 0.5), "hidden");
        let near = nearest(&obs.keypoints, &vec3(0.19, 0.02, 0.0), |k| {
            k.name.starts_with("pad")
        });
        assert_eq!(near.map(|k| k.name.as_str()), Some("pad 2"));
    }
}
