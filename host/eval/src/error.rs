//! The one error type of the crate: what made an evaluation impossible to run. A program that is
//! bad is not an error: it is a failed [`crate::Check`] in the report.

use hymes_artifact::TrustError;
use hymes_loop::LoopError;

use crate::merge::MergeError;

/// Why an evaluation (validate, merge, bench, loading a program) could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A task id the arena does not have.
    #[error("no task {0:?}: `hymes tasks` lists them")]
    UnknownTask(String),
    /// A task id that is not in the table being run (the generalisation table has its own).
    #[error("no task {0:?} in this table: `hymes tasks` lists them")]
    NotInTable(String),
    /// Neither the caller nor the program's manifest says which tasks to run it on.
    #[error("cannot tell which tasks {program} is for: {why}; pass --tasks <ids|all>")]
    NoTasks { program: String, why: String },
    /// A rate outside 0..1.
    #[error("{name} {value}: a rate between 0 and 1")]
    Rate { name: &'static str, value: f64 },
    /// The motor policy could not be read.
    #[error("cannot load the policy {policy}: {message}")]
    Policy { policy: String, message: String },
    /// The trust policy refused the program (it was not instantiated).
    #[error("{name}: refused by the trust policy: {reason}")]
    Refused { name: String, reason: TrustError },
    /// The program does not load (one line from the sandbox or the compiling child).
    #[error("{name}: {reason}")]
    Load { name: String, reason: String },
    /// The compiler could not be run at all (not: the program does not compile).
    #[error("{0}")]
    Compiler(String),
    /// The reference program of a validation could not be used.
    #[error("cannot use the reference {name}: {source}")]
    Reference {
        name: String,
        #[source]
        source: Box<EvalError>,
    },
    /// The loop could not run (an episode's own failure is in its outcome instead).
    #[error(transparent)]
    Loop(#[from] LoopError),
    /// The loop returned fewer outcomes than jobs: the checks would pass on fewer episodes.
    #[error("the loop returned no outcome for {task} seed {seed} (episode {index})")]
    MissingOutcome { task: String, seed: u64, index: u32 },
    /// The candidate's trace could not be written.
    #[error("cannot record the trace {}: {message}", .path.display())]
    Trace {
        path: std::path::PathBuf,
        message: String,
    },
    /// No program serves a task (or more than one does).
    #[error("{0}")]
    Serving(String),
    /// Shard reports that do not merge.
    #[error(transparent)]
    Merge(#[from] MergeError),
    /// The bundled programs could not be read or packed.
    #[error("bundled programs: {0}")]
    Bundled(String),
}
