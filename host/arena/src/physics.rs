//! An episode's physical constants: nominal, or drawn per episode (EVALUATION.md rule 1).
//!
//! A program must read its thresholds from its own knowledge of the robot and the task, or from
//! what it sees, never from the simulator's internals. So under [`PhysicsVariation::Varied`] each
//! constant below is its nominal value times a factor drawn uniformly from
//! `1 - VARIATION..=1 + VARIATION`, per episode, from the episode's seed and task (ChaCha8, a
//! stream apart from the layout's): a threshold that equals a nominal constant is wrong in most
//! episodes. The world, the scorer's checks, the experts (privileged: they read the true values),
//! the rendered frame and the policy's observation all read the one [`Physics`] of the episode.
//!
//! | constant | nominal | what it sets |
//! |---|---|---|
//! | `press_depth_m` | 0.010 | a press is the TCP this far below the button's top |
//! | `rearm_lift_m` | 0.020 | the press re-arms once the TCP is this far above the top (the button's travel: one factor with the depth) |
//! | `pour_tilt_rad` | 1.0 | the wrist roll since the grasp that counts a pour |
//! | `rearm_tilt_rad` | 0.35 | the roll back under which the pour re-arms |
//! | `button_top_m` | 0.03 | the button's height (its top) |
//! | handle `travel_m` | 0.08 door, 0.06 drawers | how far a handle's rail runs (one factor per handle) |
//! | object `half_height_m` | per object | its size: the grasp point sits this far above its support (one factor per object) |
//!
//! Not varied: the capture radius and the gripper's thresholds (the robot's own, which a program
//! may know), the pour radius, the button's radius, the containers.

use hymes_env::PhysicsVariation;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{
    catalog::{ITEM_COUNT, Item, Kind},
    tasks::Task,
};

/// The relative range of the variation: each varied constant is nominal times 1 +- this.
pub const VARIATION: f64 = 0.3;

const PRESS_DEPTH_M: f64 = 0.01;
const REARM_LIFT_M: f64 = 0.02;
const POUR_TILT_RAD: f64 = 1.0;
const REARM_TILT_RAD: f64 = 0.35;

/// One episode's physical constants.
#[derive(Debug, Clone, PartialEq)]
pub struct Physics {
    /// A press: the TCP this far below the button's top, metres.
    pub press_depth_m: f64,
    /// The press re-arms once the TCP is this far above the button's top, metres.
    pub rearm_lift_m: f64,
    /// A pour: the held bottle rolled more than this since the grasp, radians.
    pub pour_tilt_rad: f64,
    /// The pour re-arms once the roll is back under this, radians.
    pub rearm_tilt_rad: f64,
    /// Per item: its size factor (objects' half heights, the button's top, handles' travel), 1
    /// for what is not varied.
    scale: [f64; ITEM_COUNT],
}

impl Default for Physics {
    fn default() -> Self {
        Physics::nominal()
    }
}

impl Physics {
    /// Today's constants (every factor 1).
    pub fn nominal() -> Self {
        Physics {
            press_depth_m: PRESS_DEPTH_M,
            rearm_lift_m: REARM_LIFT_M,
            pour_tilt_rad: POUR_TILT_RAD,
            rearm_tilt_rad: REARM_TILT_RAD,
            scale: [1.0; ITEM_COUNT],
        }
    }

    /// The constants of `task`'s episode `seed` under `variation`.
    pub fn of(variation: PhysicsVariation, task: &Task, seed: u64) -> Self {
        match variation {
            PhysicsVariation::Nominal => Physics::nominal(),
            PhysicsVariation::Varied => Physics::varied(task, seed),
        }
    }

    /// Every constant drawn for `task`'s episode `seed`: nominal times a uniform factor in
    /// `1 +- VARIATION`.
    pub fn varied(task: &Task, seed: u64) -> Self {
        let mut rng = rng_for(task, seed);
        let mut factor = || rng.random_range(1.0 - VARIATION..=1.0 + VARIATION);
        let travel = factor();
        let mut p = Physics {
            press_depth_m: PRESS_DEPTH_M * travel,
            rearm_lift_m: REARM_LIFT_M * travel,
            pour_tilt_rad: POUR_TILT_RAD * factor(),
            rearm_tilt_rad: REARM_TILT_RAD * factor(),
            scale: [1.0; ITEM_COUNT],
        };
        for item in Item::ALL {
            if matches!(
                item.kind(),
                Kind::Object { .. } | Kind::Handle { .. } | Kind::Button { .. }
            ) {
                p.scale[item.slot()] = factor();
            }
        }
        p
    }

    /// The item's size factor in this episode (1 where nothing varies).
    pub fn scale(&self, item: Item) -> f64 {
        self.scale[item.slot()]
    }

    /// The item's geometry in this episode: [`Item::kind`] with its size, travel or top scaled.
    pub fn kind(&self, item: Item) -> Kind {
        let f = self.scale(item);
        match item.kind() {
            Kind::Object {
                half_height_m,
                pourable,
            } => Kind::Object {
                half_height_m: half_height_m * f,
                pourable,
            },
            Kind::Handle { axis, travel_m } => Kind::Handle {
                axis,
                travel_m: travel_m * f,
            },
            Kind::Button { radius_m, top_m } => Kind::Button {
                radius_m,
                top_m: top_m * f,
            },
            other => other,
        }
    }

    /// An object's half height in this episode (0 for anything else).
    pub fn half_height(&self, item: Item) -> f64 {
        match self.kind(item) {
            Kind::Object { half_height_m, .. } => half_height_m,
            _ => 0.0,
        }
    }
}

/// The variation's own stream: the layout's seeding (`setup.rs`) with another salt, so that the
/// layouts of the nominal and the varied arena are the same.
fn rng_for(task: &Task, seed: u64) -> ChaCha8Rng {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in task.id.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    ChaCha8Rng::seed_from_u64(h ^ seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0x5048_5953_4943_5321)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::registry;

    fn within(value: f64, nominal: f64) -> bool {
        let r = value / nominal;
        (1.0 - VARIATION - 1e-12..=1.0 + VARIATION + 1e-12).contains(&r)
    }

    #[test]
    fn the_variation_is_seeded_within_its_range_and_nominal_when_asked() {
        let task = &registry()[0];
        assert_eq!(Physics::varied(task, 7), Physics::varied(task, 7), "seeded");
        assert_ne!(Physics::varied(task, 7), Physics::varied(task, 8));
        assert_ne!(
            Physics::varied(task, 7),
            Physics::varied(&registry()[1], 7),
            "the task is part of the seed"
        );
        assert_eq!(
            Physics::of(PhysicsVariation::Nominal, task, 7),
            Physics::nominal()
        );
        assert_eq!(
            Physics::nominal().kind(Item::MicrowaveDoor),
            Item::MicrowaveDoor.kind()
        );
        let mut spread = (f64::INFINITY, f64::NEG_INFINITY);
        for task in registry() {
            for seed in 0..40 {
                let p = Physics::of(PhysicsVariation::Varied, &task, seed);
                assert!(within(p.press_depth_m, PRESS_DEPTH_M));
                assert!(within(p.pour_tilt_rad, POUR_TILT_RAD));
                assert!(within(p.rearm_tilt_rad, REARM_TILT_RAD));
                assert!(p.rearm_tilt_rad < p.pour_tilt_rad, "a pour can re-arm");
                assert!(
                    (p.rearm_lift_m / p.press_depth_m - REARM_LIFT_M / PRESS_DEPTH_M).abs() < 1e-9,
                    "one travel factor"
                );
                for item in Item::ALL {
                    let f = p.scale(item);
                    assert!(within(f, 1.0), "{item:?} {f}");
                    spread = (spread.0.min(f), spread.1.max(f));
                    if let (Kind::Object { half_height_m, .. }, Kind::Object { .. }) =
                        (item.kind(), p.kind(item))
                    {
                        assert!((p.half_height(item) - half_height_m * f).abs() < 1e-12);
                    }
                }
            }
        }
        assert!(
            spread.0 < 0.75 && spread.1 > 1.25,
            "uses its range: {spread:?}"
        );
    }

    #[test]
    fn the_world_the_scorer_and_the_expert_use_the_episodes_constants() {
        use crate::{arena::Arena, expert::Expert, expert::run_expert};
        for task in registry() {
            for seed in 0..3 {
                let physics = Physics::varied(&task, seed);
                let nominal = Arena::new(&task, seed);
                let mut arena = Arena::with_physics(&task, seed, physics.clone());
                // the same layout, each object at the height its own size puts it
                let (a, b) = (nominal.ground_truth(), arena.ground_truth());
                for (n, v) in a.items.iter().zip(&b.items) {
                    assert_eq!(n.name, v.name);
                    assert_eq!(n.position_m[..2], v.position_m[..2], "{}", n.name);
                    let item = Item::from_name(&n.name).expect("an item");
                    if item.is_object() {
                        let f = physics.scale(item);
                        let hh = physics.half_height(item);
                        assert!(
                            (v.position_m[2] - n.position_m[2] - (f - 1.0) * hh / f).abs() < 1e-9,
                            "{}: a bigger object sits higher",
                            n.name
                        );
                    }
                }
                assert_eq!(
                    arena.stages_now(),
                    nominal.stages_now(),
                    "{} {seed}: the scorer's checks agree with the varied world at the start",
                    task.id
                );
                let mut expert = Expert::new(&arena);
                run_expert(&mut arena, &mut expert);
                assert!(
                    arena.goal_reached(),
                    "{} seed {seed}: the privileged expert solves the varied episode ({physics:?})",
                    task.id
                );
            }
        }
    }
}
