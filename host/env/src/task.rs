//! Tasks as the loop sees them, and the simulator that starts their episodes.

use serde::{Deserialize, Serialize};

use crate::{Environment, Scorer};

/// A task as the loop, reports and traces see it: what it is called and what it asks. What the
/// world behind it looks like is the simulator's business.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct TaskSpec {
    /// Unique among a simulator's tasks (variants carry their own id, e.g. `...-x3`).
    pub id: String,
    /// The paper's category (`transferring`, `counting`, `sequence`, `occlusion`, `real`).
    pub category: String,
    /// The language instruction l the program and the policy get.
    pub instruction: String,
    /// Evaluation episodes of the protocol.
    pub episodes: u32,
    /// Control steps before an episode is cut off.
    pub step_limit: u32,
}

/// One episode's world: the environment the loop drives and the scorer reports read.
pub struct SimulatorEpisode {
    pub environment: Box<dyn Environment>,
    pub scorer: Box<dyn Scorer>,
}

impl std::fmt::Debug for SimulatorEpisode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimulatorEpisode").finish_non_exhaustive()
    }
}

/// Why an episode could not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    #[error("unknown task {0:?}")]
    UnknownTask(String),
    #[error("{0}")]
    Other(String),
}

/// Starts episodes: a task and a seed in, a fresh environment and its scorer out. Shared by the
/// loop's worker threads; each episode's parts live on the thread that runs it.
pub trait Simulator: Sync {
    /// Lay out `task` for `seed`.
    fn episode(&self, task: &TaskSpec, seed: u64) -> Result<SimulatorEpisode, EnvError>;
}
