//! The policy's observation vector and the ground truth.
//!
//! The policy's observation is a fixed-size `f32` vector (a small MLP flow-matching policy trains
//! on it). It is Markovian and honest: no step counter, no pour or press count. An item's slot
//! holds its position only while it is in view, by the same visibility function that decides what
//! the camera view (and so perception) reports (`World::visible`): objects on plates, in the
//! basket, tray, frypan, drainer and an open microwave are in view; objects inside a cabinet only
//! while the wrist camera looks in from above; inside a shut microwave never. Out of view the slot
//! is zeros with a 0 flag (no memory: the policy is Markovian). The cue is there only while the
//! card is.
//!
//! | entries | name | content |
//! |---|---|---|
//! | 0..5 | `joints_rad` | the five arm joints |
//! | 5 | `gripper` | opening 0..1 (0 closed) |
//! | 6..9 | `ee_position_m` | TCP x, y, z |
//! | 9..121 | `slots` | per item of [`Item::ALL`](crate::Item::ALL) (28): x, y, z, visible (1/0); zeros while out of view |
//! | 121..128 | `cue` | colour one-hot (red, green, blue), count one-hot (1..4); zeros without a card |
//!
//! The instruction is not in the vector: it reaches the policy as text beside it, and a
//! language-conditioned policy tokenizes it itself (hymes-policy's `language`). [`vocabulary_texts`]
//! is every text the arena may instruct with, for building that policy's vocabulary.
//!
//! Programs get no observation from here: they read the environment (proprioception, the camera
//! view) through `hymes-env`, and keypoints from perception (`hymes_env::SimulatedDetector`), which
//! reports an item only once the camera has shown it.

use std::collections::BTreeMap;

use serde::Serialize;

use hymes_env::{CameraView, Proprio};

use crate::catalog::{ITEM_COUNT, Item};

/// Length of [`POLICY_OBS_LAYOUT`]'s vector.
pub const POLICY_OBS_DIM: usize = 128;
/// Entries per item slot: x, y, z, visible.
pub const SLOT_DIM: usize = 4;

/// The policy observation's layout: (name, first entry, length).
pub const POLICY_OBS_LAYOUT: [(&str, usize, usize); 5] = [
    ("joints_rad", 0, 5),
    ("gripper", 5, 1),
    ("ee_position_m", 6, 3),
    ("slots", 9, ITEM_COUNT * SLOT_DIM),
    ("cue", 9 + ITEM_COUNT * SLOT_DIM, 7),
];

pub(crate) const SLOTS_AT: usize = 9;
pub(crate) const CUE_AT: usize = 9 + ITEM_COUNT * SLOT_DIM;

/// The policy's observation vector.
pub type PolicyObservation = [f32; POLICY_OBS_DIM];

/// One item's true state.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ItemTruth {
    pub name: String,
    pub position_m: [f64; 3],
    pub visible: bool,
    /// `table`, `held`, `in <container>`, `on <container>` (a shut door), or `fixture`.
    pub support: String,
    /// Handles: how far open, metres.
    pub opening_m: Option<f64>,
}

/// The ground truth: for stage checks, the simulated VLM and reports, never for the policy.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroundTruth {
    pub step: u32,
    pub items: Vec<ItemTruth>,
    pub held: Option<String>,
    /// Pours counted over each pour target, by name.
    pub pours: BTreeMap<String, u32>,
    pub presses: u32,
    pub cue: Option<String>,
    /// (stage name, completed) in order.
    pub stages: Vec<(String, bool)>,
    pub goal_reached: bool,
    /// The task state that must be remembered (e.g. "origin" -> "pad 2").
    pub hidden: BTreeMap<String, String>,
}

/// The policy's observation vector from what a robot senses, in the layout above: its
/// proprioception and what the cameras show (items by name; a card's text as the cue). A real
/// arm's environment (hymes-robot) builds the arena policy's input with it; in the arena it gives
/// the same vector as [`Arena::policy_observation`](crate::Arena::policy_observation) (the
/// arena's camera view lists exactly the items in view, at their positions).
pub fn policy_vector(proprio: &Proprio, view: &CameraView) -> PolicyObservation {
    let mut o = [0.0f32; POLICY_OBS_DIM];
    for (k, v) in proprio.joints_rad.iter().take(5).enumerate() {
        o[k] = *v as f32;
    }
    o[5] = proprio.gripper as f32;
    for k in 0..3 {
        o[6 + k] = proprio.ee_position_m[k] as f32;
    }
    for sighting in &view.in_view {
        if let Some(item) = Item::ALL.into_iter().find(|i| i.name() == sighting.name) {
            let at = SLOTS_AT + item.slot() * SLOT_DIM;
            let p = sighting.position_m;
            o[at..at + 4].copy_from_slice(&[p[0] as f32, p[1] as f32, p[2] as f32, 1.0]);
        }
    }
    match view.text.as_deref().map(str::trim) {
        Some("red") => o[CUE_AT] = 1.0,
        Some("green") => o[CUE_AT + 1] = 1.0,
        Some("blue") => o[CUE_AT + 2] = 1.0,
        Some(n) => {
            if let Ok(n @ 1..=4) = n.parse::<usize>() {
                o[CUE_AT + 2 + n] = 1.0;
            }
        }
        None => {}
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_vector_from_the_senses_is_the_arenas_own() {
        use hymes_env::Environment;
        for (task, seed) in [("real-button-count", 3), ("real-observe-pick", 1)] {
            let task = crate::Task::by_id(task).expect("registered");
            let sim = crate::ArenaSimulator::new(vec![task.clone()]);
            let (mut env, mut scorer) = sim.start(&task.spec(), seed).unwrap();
            for _ in 0..20 {
                let direct = env.policy_input();
                let sensed = policy_vector(&env.proprio(), &env.camera());
                assert_eq!(direct, sensed.to_vec(), "{}", task.id);
                let row = hymes_env::Scorer::expert(&mut scorer, 1).unwrap();
                env.execute(&row);
            }
        }
    }

    #[test]
    fn layout_tiles_the_vector() {
        let mut next = 0;
        for (_, start, len) in POLICY_OBS_LAYOUT {
            assert_eq!(start, next);
            next += len;
        }
        assert_eq!(next, POLICY_OBS_DIM);
        assert_eq!(SLOTS_AT, POLICY_OBS_LAYOUT[3].1);
        assert_eq!(CUE_AT + 7, POLICY_OBS_DIM);
    }
}
