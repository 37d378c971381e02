//! # hymes-eval: evaluating memory programs on the arena
//!
//! What `hymes validate`, `hymes merge`, `hymes bench` and `hymes run` compute, as a library that
//! `hymes learn` and any program can call; the command line only parses arguments, draws
//! progress bars and prints.
//!
//! | module | what |
//! |---|---|
//! | [`load`](Candidate) | trust, then load: a [`Candidate`]'s signatures checked under a [`TrustPolicy`](hymes_artifact::TrustPolicy) before a [`Compiler`] ever sees it |
//! | validate | [`validate`] a [`ValidateSpec`] into a [`Report`]: checks `load`, `trust`, `limits`, `determinism`, `scores`, `reference` (a regression bound, or a gain to beat); optionally the candidate's episodes recorded as an MCAP trace |
//! | shard | [`Shard`] `I/N` and [`shard_jobs`]: whole lockstep blocks of [`hymes_loop::blocks`] per shard |
//! | merge | [`merge`] shard reports into the one-machine report (checks recomputed) |
//! | junit | [`junit_xml`]: a report's checks as JUnit XML |
//! | [`bench_table`] | the bench's tables: CSR and TSR per task, category and overall per arm, the real-robot analogues apart, the ablation's rows |
//! | bench | [`run_arm`] over a task set, [`BenchPrograms`], [`bench_protocol`], the tables' arms ([`table_runs`], [`ablation_runs`]) |
//! | tasks | task sets ([`bench_tasks`], [`generalisation_tasks`], [`ABLATION_TASKS`]), [`tasks_for`] a validation, [`family`] and [`serves`] |
//! | [`bundled`] | the bundled programs, packed with their manifests and embedded ([`bundled()`]); which serves a task is their manifests' `tasks` |
//! | policy | [`policy_for`], [`policy_identity`] |
//!
//! ## Validating a candidate against the current program
//!
//! ```no_run
//! use hymes_eval::{Candidate, ValidateSpec, bundled, junit_xml, tasks_for, validate};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let candidate = Candidate::new("candidate.wasm", std::fs::read("candidate.wasm")?);
//! // The tasks its manifest names (or pass ids: `&["real-button-count".into()]`).
//! let tasks = tasks_for(&[], candidate.manifest().as_ref().map(|m| &m.tasks[..]), &candidate.name)?;
//! let current = bundled()?.serving(&tasks[0])?.candidate();
//! let mut spec = ValidateSpec::new(candidate, tasks);
//! spec.episodes = Some(10);
//! spec.seed = 10000; // development seeds (EVALUATION.md rule 4)
//! spec.reference = Some(current);
//! spec.max_regression = 0.05;
//! let report = validate(&spec)?;
//! println!("passed: {}, TSR {:?}", report.passed, report.overall().map(|s| s.tsr));
//! std::fs::write("report.xml", junit_xml(&report))?;
//! # Ok(()) }
//! ```
//!
//! `hymes learn` validates each candidate this way against the program it would replace, with
//! `spec.min_gain` (its margin: the `reference` check fails unless the candidate's TSR beats the
//! reference's by it) and `spec.record` (the candidate's trace, which the next round's failure
//! digest reads with the report's outcomes).
//!
//! [`ValidateSpec::new`] compiles in this process ([`InProcess`]); a caller validating untrusted
//! candidates should pass a bounded [`Compiler`] (the command line's compiles in a child process
//! with a time and memory bound). Shards: run the same spec with `spec.shard = "k/N".parse()?` on
//! N machines and [`merge`] their reports; the merged report equals the one-machine report in
//! everything but `execution`.
//!
//! Every report carries its protocol (EVALUATION.md rule 6); two reports with different protocols
//! are not compared, and [`merge`] refuses shards whose settings differ.

mod bench;
pub mod bench_table;
pub mod bundled;
mod checks;
mod error;
mod junit;
mod load;
mod merge;
mod policy;
mod report;
mod shard;
mod tasks;
mod validate;

pub use bench::{
    ArmRun, BenchPrograms, BenchSetup, Variant, ablation_runs, bench_protocol, in_table_order,
    run_arm, table_runs,
};
pub use bundled::{Bundled, BundledProgram, bundled};
pub use checks::{ReportInputs, assemble};
pub use error::EvalError;
pub use junit::junit_xml;
pub use load::{Candidate, Compiler, InProcess, Loaded, load_check, load_trusted, trust_check};
pub use merge::{MergeError, merge, merge_labelled};
pub use policy::{policy_for, policy_identity};
pub use report::{Check, Execution, Report, Rerun, Settings, Status, TaskScore};
pub use shard::{Shard, determinism_jobs, shard_jobs};
pub use tasks::{
    ABLATION_TASKS, TaskSet, bench_tasks, family, generalisation_tasks, serves, tasks_for,
};
pub use validate::{ValidateSpec, validate};
