//! How a program is scored and checked: hymes-eval's validation ([`hymes_eval::validate`]), the
//! one `hymes validate` runs. Learn only says which program, which seeds, where to record the
//! trace and what to compare against.
//!
//! - round 0 and the held-out run: the program alone (checks `load`, `limits`, `determinism`,
//!   `scores`), its episodes recorded;
//! - a candidate: against the current program as the `reference` on the same development
//!   seeds, with learn's margin as the `reference` check's minimum gain, so a candidate is kept
//!   exactly when hymes-eval's report passes, and the reasons of a rejection are its checks'.
//!
//! The report's outcomes and the recorded trace are what the next round's failure digest reads
//! ([`crate::digest`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use hymes_arena::Task;
use hymes_eval::{Candidate, Compiler, Report, Status, TaskScore, ValidateSpec};
use hymes_loop::{Actor, VlmBackend};
use hymes_policy::PolicySource;
use serde::{Deserialize, Serialize};

use crate::LearnError;

/// Which episodes to run: seeds `seed..seed + episodes` of every task.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub seed: u64,
    pub episodes: u32,
    /// Record every episode of the program here (an MCAP trace `hymes replay` and the digest
    /// read).
    pub record: Option<PathBuf>,
}

/// A program's validation: hymes-eval's report and the trace of its episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub report: Report,
    /// The trace of the program's episodes, when one was recorded.
    pub trace: Option<PathBuf>,
}

impl Evaluation {
    /// The score over every task (zeros when the program did not load).
    pub fn overall(&self) -> TaskScore {
        self.report.overall().cloned().unwrap_or(TaskScore {
            task: "*".into(),
            episodes: 0,
            csr: 0.0,
            tsr: 0.0,
            failures: 0,
            reference_tsr: None,
        })
    }

    /// Whether the program loaded.
    pub fn loaded(&self) -> bool {
        self.report.load.status == Status::Pass
    }

    /// The failed checks' reasons, `name: reason`.
    pub fn failed_checks(&self) -> Vec<String> {
        self.report
            .checks
            .iter()
            .filter(|c| c.status == Status::Fail)
            .map(|c| format!("{}: {}", c.name, c.reason))
            .collect()
    }
}

/// The program a candidate is validated against: the current one, and the TSR gain asked of
/// the candidate over it.
#[derive(Debug, Clone, Copy)]
pub struct Reference<'a> {
    pub path: &'a Path,
    /// Its name in the report.
    pub name: &'a str,
    /// `--margin`: hymes-eval's `min_gain`.
    pub margin: f64,
}

/// What every validation of a learn run shares: the tasks, the policy, who moves the arm, the
/// VLM, the workers, and the (bounded) compiler of candidates.
pub struct Validator {
    pub tasks: Vec<Task>,
    pub policy: PolicySource,
    pub actor: Actor,
    /// Worker threads (0: one per core).
    pub workers: usize,
    pub vlm: VlmBackend,
    /// Compiles each program; the command line's is a child process with a time and memory bound.
    pub compiler: Arc<dyn Compiler>,
}

impl std::fmt::Debug for Validator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Validator")
            .field("tasks", &self.tasks())
            .field("actor", &self.actor)
            .field("policy", &self.policy)
            .finish_non_exhaustive()
    }
}

/// A program file as hymes-eval's candidate, named `name` in the report.
fn candidate(path: &Path, name: &str) -> Result<Candidate, LearnError> {
    let bytes = std::fs::read(path).map_err(|e| LearnError::io(path, "read", e))?;
    Ok(Candidate::new(name, bytes))
}

impl Validator {
    /// The tasks it runs, by id.
    pub fn tasks(&self) -> Vec<String> {
        self.tasks.iter().map(|t| t.id.clone()).collect()
    }

    /// Validate the program at `path` (named `name` in the report) on `plan`'s episodes; with a
    /// `reference`, against it on the same episodes. An error is "could not validate" (the
    /// policy would not open, the reference does not load); a program that does not load or
    /// fails a check is a report that says so.
    pub fn validate(
        &self,
        path: &Path,
        name: &str,
        plan: &Plan,
        reference: Option<Reference<'_>>,
    ) -> Result<Evaluation, LearnError> {
        let mut spec = ValidateSpec::new(candidate(path, name)?, self.tasks.clone());
        spec.episodes = Some(plan.episodes);
        spec.seed = plan.seed;
        spec.policy = self.policy.clone();
        spec.actor = self.actor;
        spec.workers = self.workers;
        spec.vlm = self.vlm.clone();
        spec.compiler = self.compiler.clone();
        spec.record = plan.record.clone();
        if let Some(r) = reference {
            spec.reference = Some(candidate(r.path, r.name)?);
            // A candidate may not fall below the current program; it must beat it by the margin.
            spec.max_regression = 0.0;
            spec.min_gain = r.margin;
        }
        let report = hymes_eval::validate(&spec)?;
        // A program that did not load ran no episode: there is no trace to point at.
        let trace = plan.record.clone().filter(|p| p.is_file());
        Ok(Evaluation { report, trace })
    }
}
