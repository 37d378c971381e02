//! The validation report: what was asked, the checks with their reasons, the scores, and the
//! inputs the checks were computed from (so a merge recomputes them exactly).
//!
//! Checks, in order: `load` (it loads and implements a supported interface), `trust` (with a trust
//! policy: intact and signed by a trusted key; otherwise skipped), `limits` (no trap or limit hit
//! in any episode, with the fuel and memory peaks), `determinism` (the first episode of every
//! task, run again on its own, gives the same digest), `scores` (TSR and CSR against the minima)
//! and `reference` (TSR regression against a reference program on the same jobs). A report
//! passes when no check failed.

use hymes_loop::record::{EpisodeOutcome, Identity};
use serde::{Deserialize, Serialize};

/// A check's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Pass,
    Fail,
    Skip,
}

impl Status {
    /// How the command line tags it: `PASS`, `FAIL`, `SKIP`.
    pub fn tag(self) -> &'static str {
        match self {
            Status::Pass => "PASS",
            Status::Fail => "FAIL",
            Status::Skip => "SKIP",
        }
    }
}

/// One named check with its reason (and, for failures, the details: one line per episode).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Check {
    pub name: String,
    pub status: Status,
    pub reason: String,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub details: Vec<String>,
}

impl Check {
    pub fn new(name: &str, status: Status, reason: impl Into<String>) -> Check {
        Check {
            name: name.into(),
            status,
            reason: reason.into(),
            details: Vec::new(),
        }
    }
}

/// What was asked: equal in every shard of one validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    pub tasks: Vec<String>,
    /// Episodes per task; None: each task's protocol count.
    pub episodes: Option<u32>,
    pub seed: u64,
    /// Jobs in the whole validation (all shards).
    pub jobs: usize,
    /// The lockstep batch shards are cut by.
    pub batch: usize,
    pub actor: String,
    pub trust_policy: bool,
    pub min_tsr: f64,
    pub min_csr: f64,
    pub max_regression: Option<f64>,
    /// Smallest TSR gain over the reference's (0: none asked; not written then).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub min_gain: f64,
    /// How the scores were made (seeds, step limits, perception, VLM, PACE, digests).
    pub protocol: hymes_loop::Protocol,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// One determinism re-run: the episode's digest in the run and on its own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rerun {
    pub index: u32,
    pub task: String,
    pub seed: u64,
    pub digest: String,
    pub rerun_digest: String,
}

/// Scores of one task (or of all: task `*`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskScore {
    pub task: String,
    pub episodes: usize,
    pub csr: f64,
    pub tsr: f64,
    pub failures: usize,
    pub reference_tsr: Option<f64>,
}

/// How the report was produced; the only part a merged report and a one-machine report differ in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Execution {
    /// Shards of `of` this report holds, 1-based, sorted.
    pub shards: Vec<u32>,
    pub of: u32,
    /// Seconds the validation ran (summed over shards).
    pub seconds: f64,
}

/// The JSON report of `hymes validate` and `hymes merge`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub hymes_version: String,
    pub program: Identity,
    pub reference: Option<Identity>,
    pub policy: Identity,
    pub settings: Settings,
    pub passed: bool,
    pub checks: Vec<Check>,
    /// Per task, then `*` for all.
    pub scores: Vec<TaskScore>,
    /// Inputs of the checks: the load and trust verdicts, every episode of the candidate and the
    /// reference (job order), the determinism re-runs.
    pub load: Check,
    pub trust: Check,
    pub outcomes: Vec<EpisodeOutcome>,
    pub reference_outcomes: Vec<EpisodeOutcome>,
    pub determinism: Vec<Rerun>,
    pub execution: Execution,
}

impl Report {
    /// The check named `name`, if the report has it.
    pub fn check(&self, name: &str) -> Option<&Check> {
        self.checks.iter().find(|c| c.name == name)
    }

    /// The score over every task (`*`).
    pub fn overall(&self) -> Option<&TaskScore> {
        self.scores.iter().find(|s| s.task == "*")
    }

    /// The report as the JSON `hymes validate --report` writes (pretty, ending in a newline).
    pub fn to_json(&self) -> String {
        // A report is plain data (strings, numbers, lists): serialising it cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default() + "\n"
    }

    /// A report read back from its JSON.
    pub fn from_json(text: &str) -> Result<Report, serde_json::Error> {
        serde_json::from_str(text)
    }
}
