//! Why a run cannot run: below the runner, its backends and its jobs, which all speak it.

/// Why a run could not run (an episode's own failure is in its outcome instead).
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    #[error("cannot open the policy {policy}: {message}")]
    Policy { policy: String, message: String },
    #[error(
        "the policy's actions ({dim} numbers a row) do not fit the environment's {space} ({expected})"
    )]
    ActionSpace {
        dim: usize,
        space: String,
        expected: usize,
    },
    #[error("HyMeS mode needs a program")]
    NoProgram,
    #[error("policy inference failed: {0}")]
    Sampling(String),
    #[error("cannot start an episode of {task} (seed {seed}): {message}")]
    Environment {
        task: String,
        seed: u64,
        message: String,
    },
}
