//! The bimodal toy of issue 4 part 7: demonstrations of one motion that ends at either of two
//! equally likely places, the situation where memory, not the policy, must pick the mode.
//!
//! Actions are absolute end-effector positions (3 columns), episodes of [`TOY_HORIZON`] steps
//! from [`TOY_START`] to [`TOY_MODES`]`[m]`, with small noise. The observation is the episode
//! phase t / horizon, so the chunk seen at phase 0 is the whole motion.

use nalgebra::Vector3;

use crate::policy::ActionSpace;
use crate::rng::Rng;
use crate::train::demos::Episode;
use crate::train::{DEMOS_FORMAT, Demos};

pub const TOY_HORIZON: usize = 4;
pub const TOY_START: [f64; 3] = [0.2, 0.0, 0.15];
/// The two end points: mode 0 to the left (+y), mode 1 to the right (-y).
pub const TOY_MODES: [[f64; 3]; 2] = [[0.3, 0.15, 0.05], [0.3, -0.15, 0.05]];

/// `episodes` demonstrations, alternating between the two modes.
pub fn bimodal_demos(seed: u64, episodes: usize) -> Demos {
    let mut rng = Rng::new(seed);
    let episodes = (0..episodes)
        .map(|e| {
            let end = TOY_MODES[e % 2];
            let actions = (1..=TOY_HORIZON)
                .map(|t| {
                    let s = t as f64 / TOY_HORIZON as f64;
                    (0..3)
                        .map(|k| TOY_START[k] + s * (end[k] - TOY_START[k]) + 0.005 * rng.normal())
                        .collect()
                })
                .collect();
            let observations = (0..TOY_HORIZON)
                .map(|t| vec![t as f64 / TOY_HORIZON as f64])
                .collect();
            Episode {
                observations,
                actions,
                ..Episode::default()
            }
        })
        .collect();
    Demos {
        format: DEMOS_FORMAT.into(),
        action_space: ActionSpace::EeAbsolute,
        action_dim: 3,
        observation_dim: 1,
        delta_scale_m: None,
        gripper: None,
        episodes,
    }
}

/// Which mode a sampled chunk (absolute positions, not normalised) went to: the sign of its last y.
pub fn toy_mode(chunk: &[f64]) -> usize {
    let last = Vector3::new(
        chunk[chunk.len() - 3],
        chunk[chunk.len() - 2],
        chunk[chunk.len() - 1],
    );
    usize::from(last.y < 0.0)
}
