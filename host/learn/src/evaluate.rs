//! How a program is scored and checked: the [`Evaluator`] seam, and [`LoopEvaluator`], its
//! implementation on hymes-loop's public API (the arena's simulator, `jobs`, `RunSetup`, `run`).
//!
//! The checks are those of `hymes validate`: `load` (it loads and implements a supported
//! interface, compiled with the caller's bound), `limits` (no trap or limit hit in any episode),
//! `determinism` (the first episode of every task, run again on its own, gives the same digest)
//! and the scores (TSR, CSR per task and over all). This file is the one to switch when the
//! evaluation library (hymes-eval) takes these over; nothing else here knows how scores are made.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use hymes_arena::{ArenaSimulator, Task};
use hymes_loop::record::{EpisodeOutcome, Identity, Mode, RunMeta};
use hymes_loop::{Actor, Job, LoopConfig, Protocol, RunSetup, TaskProtocol, TraceWriter, jobs};
use hymes_policy::PolicySource;
use hymes_runtime::Program;
use serde::{Deserialize, Serialize};

use crate::LearnError;

/// Which episodes to run: seeds `seed..seed + episodes` of every task.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub seed: u64,
    pub episodes: u32,
    /// Record every episode here (an MCAP trace `hymes replay` and the digest read).
    pub record: Option<PathBuf>,
}

/// A check's verdict, as `hymes validate` writes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Pass,
    Fail,
    Skip,
}

/// One named check with its reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Check {
    pub name: String,
    pub status: Status,
    pub reason: String,
}

impl Check {
    fn new(name: &str, status: Status, reason: impl Into<String>) -> Check {
        Check {
            name: name.into(),
            status,
            reason: reason.into(),
        }
    }
}

/// Scores of one task, or of all (`*`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Score {
    pub task: String,
    pub episodes: usize,
    pub tsr: f64,
    pub csr: f64,
    pub failures: usize,
}

/// What an evaluation found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    pub program: Identity,
    /// `hymes:program@` version the component implements, when it loaded.
    pub interface: Option<String>,
    pub checks: Vec<Check>,
    /// Per task, then `*`.
    pub scores: Vec<Score>,
    pub outcomes: Vec<EpisodeOutcome>,
    pub protocol: Protocol,
    /// The trace of the run, when one was recorded.
    pub trace: Option<PathBuf>,
}

impl Evaluation {
    /// The score over every task.
    pub fn overall(&self) -> Score {
        self.scores
            .iter()
            .find(|s| s.task == "*")
            .cloned()
            .unwrap_or(Score {
                task: "*".into(),
                episodes: 0,
                tsr: 0.0,
                csr: 0.0,
                failures: 0,
            })
    }

    /// The failed checks' reasons, `name: reason`.
    pub fn failed_checks(&self) -> Vec<String> {
        self.checks
            .iter()
            .filter(|c| c.status == Status::Fail)
            .map(|c| format!("{}: {}", c.name, c.reason))
            .collect()
    }
}

/// Scores and checks a program component.
pub trait Evaluator {
    /// Run `component` on `plan`'s episodes. An error is "could not evaluate" (the policy would
    /// not open); a program that does not load or fails is an [`Evaluation`] that says so.
    fn evaluate(&self, component: &Path, plan: &Plan) -> Result<Evaluation, LearnError>;

    /// The tasks it runs, by id.
    fn tasks(&self) -> Vec<String>;
}

/// Loads a component's bytes into a program, or says why not (bounded as the caller sees fit:
/// the CLI compiles in a child process first).
pub type Loader = Box<dyn Fn(&[u8]) -> Result<Program, String> + Send + Sync>;

/// The evaluator on hymes-loop's public API and the built-in arena.
pub struct LoopEvaluator {
    pub tasks: Vec<Task>,
    pub config: LoopConfig,
    pub actor: Actor,
    pub policy: PolicySource,
    /// Its identity, for the protocol.
    pub policy_identity: Identity,
    pub loader: Loader,
}

impl std::fmt::Debug for LoopEvaluator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoopEvaluator")
            .field(
                "tasks",
                &self.tasks.iter().map(|t| &t.id).collect::<Vec<_>>(),
            )
            .field("actor", &self.actor)
            .field("policy", &self.policy)
            .finish_non_exhaustive()
    }
}

fn mean(xs: impl Iterator<Item = f64>) -> (usize, f64) {
    let (mut n, mut sum) = (0usize, 0.0);
    for x in xs {
        n += 1;
        sum += x;
    }
    (n, if n == 0 { 0.0 } else { sum / n as f64 })
}

/// TSR and CSR of `outcomes`, as `task`.
pub fn score(task: &str, outcomes: &[&EpisodeOutcome]) -> Score {
    let (n, tsr) = mean(outcomes.iter().map(|o| o.tsr));
    let (_, csr) = mean(outcomes.iter().map(|o| o.csr));
    Score {
        task: task.into(),
        episodes: n,
        tsr,
        csr,
        failures: outcomes.iter().filter(|o| o.failure.is_some()).count(),
    }
}

impl LoopEvaluator {
    fn protocol(&self, plan: &Plan, program: &Identity) -> Protocol {
        let tasks = self
            .tasks
            .iter()
            .map(|t| TaskProtocol {
                id: t.id.clone(),
                category: t.category.as_str().into(),
                episodes: plan.episodes,
                seeds: [plan.seed, plan.seed + u64::from(plan.episodes.max(1)) - 1],
                step_limit: t.step_limit,
                policy: self.policy_identity.clone(),
                program: Some(program.clone()),
            })
            .collect();
        Protocol::new(&self.config, self.actor, tasks)
    }

    fn run(
        &self,
        simulator: &ArenaSimulator,
        program: &Program,
        jobs: &[Job],
        config: &LoopConfig,
        mut writer: Option<&mut TraceWriter>,
    ) -> Result<Vec<EpisodeOutcome>, LearnError> {
        let setup = RunSetup {
            simulator,
            policy: &self.policy,
            program: Some(program),
            mode: Mode::Hymes,
            actor: self.actor,
            config,
        };
        let mut write_error = None;
        let mut outcomes = hymes_loop::run(setup, jobs, |finished| {
            if let Some(w) = writer.as_deref_mut().filter(|_| write_error.is_none())
                && let Err(e) = w.episode(finished)
            {
                write_error = Some(e);
            }
        })
        .map_err(|e| LearnError::Evaluation(e.to_string()))?;
        if let Some(e) = write_error {
            return Err(LearnError::Evaluation(format!(
                "writing the trace failed: {e}"
            )));
        }
        outcomes.sort_by_key(|o| o.index);
        if let Some(j) = jobs
            .iter()
            .find(|j| !outcomes.iter().any(|o| o.index == j.index))
        {
            return Err(LearnError::Evaluation(format!(
                "the loop returned no outcome for {} seed {}",
                j.task.id, j.seed
            )));
        }
        Ok(outcomes)
    }
}

impl Evaluator for LoopEvaluator {
    fn tasks(&self) -> Vec<String> {
        self.tasks.iter().map(|t| t.id.clone()).collect()
    }

    fn evaluate(&self, component: &Path, plan: &Plan) -> Result<Evaluation, LearnError> {
        let bytes = std::fs::read(component).map_err(|e| LearnError::io(component, "read", e))?;
        let identity = Identity {
            name: component
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            digest: hymes_policy::policy::sha256_hex(&bytes),
        };
        let protocol = self.protocol(plan, &identity);
        let program = match (self.loader)(&bytes) {
            Ok(p) => p,
            Err(reason) => {
                return Ok(Evaluation {
                    program: identity,
                    interface: None,
                    checks: vec![Check::new("load", Status::Fail, reason)],
                    scores: vec![],
                    outcomes: vec![],
                    protocol,
                    trace: None,
                });
            }
        };
        let interface = program.info().interface.to_string();
        let load = Check::new(
            "load",
            Status::Pass,
            format!("loads; implements hymes:program@{interface}"),
        );
        let simulator = ArenaSimulator::new(self.tasks.clone());
        let specs: Vec<_> = self.tasks.iter().map(Task::spec).collect();
        let all = jobs(&specs, Some(plan.episodes), plan.seed);
        let config = LoopConfig {
            record_steps: plan.record.is_some(),
            ..self.config.clone()
        };
        let mut writer = match &plan.record {
            Some(path) => {
                let meta = RunMeta {
                    hymes_version: env!("CARGO_PKG_VERSION").into(),
                    mode: Mode::Hymes,
                    judge: config.judge,
                    policy: self.policy_identity.clone(),
                    program: Some(identity.clone()),
                    settings: config.settings(),
                };
                if let Some(parent) = path.parent() {
                    std::fs::create_dir_all(parent)
                        .map_err(|e| LearnError::io(parent, "create", e))?;
                }
                Some(TraceWriter::create(path, &meta).map_err(|e| {
                    LearnError::Evaluation(format!("cannot record {}: {e}", path.display()))
                })?)
            }
            None => None,
        };
        let outcomes = self.run(&simulator, &program, &all, &config, writer.as_mut())?;
        if let Some(w) = writer {
            w.finish()
                .map_err(|e| LearnError::Evaluation(format!("cannot finish the trace: {e}")))?;
        }
        // Determinism: the first episode of every task, on its own (another batch), unrecorded.
        let quiet = LoopConfig {
            record_steps: false,
            ..self.config.clone()
        };
        let mut seen = BTreeSet::new();
        let mut differ = Vec::new();
        let mut rerun = Vec::new();
        for job in all.iter().filter(|j| seen.insert(j.task.id.clone())) {
            let again = self.run(
                &simulator,
                &program,
                std::slice::from_ref(job),
                &quiet,
                None,
            )?;
            let first = outcomes.iter().find(|o| o.index == job.index);
            if let (Some(a), Some(b)) = (first, again.first()) {
                rerun.push(format!("{} seed {}", job.task.id, job.seed));
                if a.digest != b.digest {
                    differ.push(format!(
                        "{} seed {}: digest {} then {}",
                        job.task.id, job.seed, a.digest, b.digest
                    ));
                }
            }
        }
        let determinism = match differ.first() {
            None => Check::new(
                "determinism",
                Status::Pass,
                format!(
                    "the same digest when run again on its own: {}",
                    rerun.join(", ")
                ),
            ),
            Some(first) => Check::new(
                "determinism",
                Status::Fail,
                format!(
                    "{} of {} episodes differ when run again: {first}",
                    differ.len(),
                    rerun.len()
                ),
            ),
        };
        let failed: Vec<String> = outcomes
            .iter()
            .filter_map(|o| {
                o.failure.as_ref().map(|f| {
                    format!(
                        "{} seed {}: {} at control step {}: {}",
                        o.task, o.seed, f.kind, f.control_step, f.message
                    )
                })
            })
            .collect();
        let fuel = outcomes.iter().map(|o| o.fuel_peak).max().unwrap_or(0);
        let memory = outcomes.iter().map(|o| o.memory_peak).max().unwrap_or(0);
        let limits = match failed.first() {
            None => Check::new(
                "limits",
                Status::Pass,
                format!(
                    "no trap or limit hit in {} episodes; fuel peak {fuel} per call, memory \
                     peak {memory} bytes",
                    outcomes.len()
                ),
            ),
            Some(first) => Check::new(
                "limits",
                Status::Fail,
                format!(
                    "{} of {} episodes ended by a program failure; first: {first}",
                    failed.len(),
                    outcomes.len()
                ),
            ),
        };
        let mut scores: Vec<Score> = self
            .tasks
            .iter()
            .map(|t| {
                let ours: Vec<&EpisodeOutcome> =
                    outcomes.iter().filter(|o| o.task == t.id).collect();
                score(&t.id, &ours)
            })
            .collect();
        scores.push(score("*", &outcomes.iter().collect::<Vec<_>>()));
        Ok(Evaluation {
            program: identity,
            interface: Some(interface),
            checks: vec![load, limits, determinism],
            scores,
            outcomes,
            protocol,
            trace: plan.record.clone(),
        })
    }
}
