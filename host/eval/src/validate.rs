//! Validation: the yes-or-no a CI job (or `hymes learn`) asks of a candidate program before any
//! robot runs it, with a reason for every check (see [`crate::report`] for the checks).
//!
//! Order matters: the candidate's trust is checked before it is compiled (a refused artifact is
//! never instantiated), the reference must pass the same trust policy, and every job of the
//! shard must come back with an outcome, or the checks would pass on fewer episodes.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use hymes_arena::{ArenaSimulator, Task};
use hymes_artifact::TrustPolicy;
use hymes_loop::record::{EpisodeOutcome, Identity, Mode, RunMeta};
use hymes_loop::{
    Actor, Backends, Job, LoopConfig, PhysicsVariation, RunSetup, TraceWriter, VlmBackend, jobs,
};
use hymes_policy::PolicySource;
use hymes_runtime::Program;

use crate::checks::{ReportInputs, assemble};
use crate::load::{Candidate, Compiler, InProcess, load_check, load_trusted, trust_check};
use crate::report::{Execution, Report, Rerun, Settings};
use crate::shard::{Shard, determinism_jobs, shard_jobs};
use crate::{EvalError, policy_identity};

/// What to validate and against what.
#[derive(Clone)]
pub struct ValidateSpec {
    /// The candidate program (a component or a packed artifact).
    pub candidate: Candidate,
    /// A program to compare against on the same jobs (the `reference` check).
    pub reference: Option<Candidate>,
    /// The tasks to run it on ([`crate::tasks_for`] picks them from a request or the manifest).
    pub tasks: Vec<Task>,
    /// Episodes per task (None: the task's protocol count).
    pub episodes: Option<u32>,
    /// First seed; episode k of a task uses seed S + k.
    pub seed: u64,
    /// Refuse (check `trust` fails) unless the candidate is an intact artifact signed by a key
    /// of this policy; the reference must pass it too.
    pub trust: Option<TrustPolicy>,
    /// Lowest acceptable task success rate, 0..1.
    pub min_tsr: f64,
    /// Lowest acceptable completed-stage rate, 0..1.
    pub min_csr: f64,
    /// Largest acceptable TSR drop below the reference's, 0..1 (only with a reference).
    pub max_regression: f64,
    /// Smallest TSR gain over the reference's the candidate must show, 0..1 (only with a
    /// reference; `hymes learn` keeps a candidate only when it beats the current program by it).
    pub min_gain: f64,
    /// Which part of the jobs to run ([`Shard::WHOLE`]: all).
    pub shard: Shard,
    /// The motor policy every task runs.
    pub policy: PolicySource,
    /// Who moves the arm: the policy, or the arena's scripted expert (tests the program alone).
    pub actor: Actor,
    /// Worker threads (0: one per core).
    pub workers: usize,
    /// Where VLM verdicts come from. A real VLM is not deterministic: the `determinism` check
    /// then compares answers that may differ.
    pub vlm: VlmBackend,
    /// The arena's physical constants: varied per episode (the default) or nominal.
    pub physics: PhysicsVariation,
    /// Compiles the candidate and the reference (the command line's is a bounded child process).
    pub compiler: Arc<dyn Compiler>,
    /// Record the candidate's episodes of this shard, every control step, as an MCAP trace here
    /// (what `hymes replay` and `hymes learn`'s failure digest read). The determinism re-runs
    /// and the reference are not recorded; the scores do not depend on it. A file already there
    /// is removed first, so none is left when nothing was recorded.
    pub record: Option<PathBuf>,
}

impl std::fmt::Debug for ValidateSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ValidateSpec")
            .field("candidate", &self.candidate.name)
            .field("reference", &self.reference.as_ref().map(|r| &r.name))
            .field(
                "tasks",
                &self.tasks.iter().map(|t| t.id.as_str()).collect::<Vec<_>>(),
            )
            .field("episodes", &self.episodes)
            .field("seed", &self.seed)
            .field("shard", &self.shard)
            .field("policy", &self.policy)
            .field("actor", &self.actor)
            .field("physics", &self.physics)
            .field("record", &self.record)
            .finish_non_exhaustive()
    }
}

impl ValidateSpec {
    /// `candidate` on `tasks` with the defaults: each task's protocol count of episodes from seed
    /// 0, no trust policy, no thresholds, no reference, one machine, the committed arena policy,
    /// the policy moving the arm, the simulated VLM, compiled in this process, no trace.
    pub fn new(candidate: Candidate, tasks: Vec<Task>) -> ValidateSpec {
        ValidateSpec {
            candidate,
            reference: None,
            tasks,
            episodes: None,
            seed: 0,
            trust: None,
            min_tsr: 0.0,
            min_csr: 0.0,
            max_regression: 0.0,
            min_gain: 0.0,
            shard: Shard::WHOLE,
            policy: crate::policy_for(None),
            actor: Actor::Policy,
            workers: 0,
            vlm: LoopConfig::default().vlm,
            physics: PhysicsVariation::Varied,
            compiler: Arc::new(InProcess),
            record: None,
        }
    }
}

/// Runs the validation `spec` asks for and returns its report (`passed` says whether every check
/// passed or was skipped). `Err`: it could not run (a bad rate, an unreadable policy, a
/// reference that is refused or does not load, the loop failing).
pub fn validate(spec: &ValidateSpec) -> Result<Report, EvalError> {
    let started = Instant::now();
    for (name, value) in [
        ("min-tsr", spec.min_tsr),
        ("min-csr", spec.min_csr),
        ("max-regression", spec.max_regression),
        ("min-gain", spec.min_gain),
    ] {
        if !(0.0..=1.0).contains(&value) {
            return Err(EvalError::Rate { name, value });
        }
    }
    let policy = policy_identity(&spec.policy)?;
    let reference = match &spec.reference {
        Some(r) => Some(
            load_trusted(r, spec.trust.as_ref(), spec.compiler.as_ref()).map_err(|e| {
                EvalError::Reference {
                    name: r.name.clone(),
                    source: Box::new(e),
                }
            })?,
        ),
        None => None,
    };
    let program_identity = spec.candidate.identity();
    // A trace left at the path by an earlier run is not this candidate's (it may not load, or
    // this shard may have no job, and then nothing is recorded).
    if let Some(path) = &spec.record
        && let Err(e) = std::fs::remove_file(path)
        && e.kind() != std::io::ErrorKind::NotFound
    {
        return Err(EvalError::Trace {
            path: path.clone(),
            message: e.to_string(),
        });
    }

    // trust, then load: a refused artifact is never instantiated.
    let bytes = &spec.candidate.bytes;
    let trust = trust_check(bytes, spec.trust.as_ref());
    let (load, program) = load_check(bytes, &trust, spec.compiler.as_ref())?;

    let base = LoopConfig {
        workers: spec.workers,
        vlm: spec.vlm.clone(),
        physics: spec.physics,
        ..LoopConfig::default()
    };
    let simulator = ArenaSimulator::new(spec.tasks.clone()).with_physics(spec.physics);
    let specs: Vec<_> = spec.tasks.iter().map(Task::spec).collect();
    let all = jobs(&specs, spec.episodes, spec.seed);
    let mine = shard_jobs(&all, base.batch, spec.shard);
    let run = |program: &Program,
               jobs: &[Job],
               record: Option<&Path>|
     -> Result<Vec<EpisodeOutcome>, EvalError> {
        if jobs.is_empty() {
            return Ok(Vec::new());
        }
        let recording = LoopConfig {
            record_steps: true,
            ..base.clone()
        };
        let mut writer = match record {
            Some(path) => Some(trace_writer(path, &recording, &policy, &program_identity)?),
            None => None,
        };
        let config = if writer.is_some() { &recording } else { &base };
        let setup = RunSetup {
            simulator: &simulator,
            backends: Backends::standard(&spec.policy, config),
            program: Some(program),
            mode: Mode::Hymes,
            actor: spec.actor,
            config,
        };
        let mut write_error = None;
        let mut outcomes = hymes_loop::run(setup, jobs, |finished| {
            if let Some(w) = writer.as_mut().filter(|_| write_error.is_none())
                && let Err(e) = w.episode(finished)
            {
                write_error = Some(e);
            }
        })?;
        if let (Some(path), Some(e)) = (record, write_error) {
            return Err(EvalError::Trace {
                path: path.to_path_buf(),
                message: e.to_string(),
            });
        }
        if let (Some(path), Some(w)) = (record, writer) {
            w.finish().map_err(|e| EvalError::Trace {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
        }
        outcomes.sort_by_key(|o| o.index);
        // Every job must have its outcome, or the checks would pass on fewer episodes.
        if let Some(j) = jobs
            .iter()
            .find(|j| !outcomes.iter().any(|o| o.index == j.index))
        {
            return Err(EvalError::MissingOutcome {
                task: j.task.id.clone(),
                seed: j.seed,
                index: j.index,
            });
        }
        Ok(outcomes)
    };
    let mut outcomes = Vec::new();
    let mut determinism = Vec::new();
    if let Some(p) = &program {
        outcomes = run(p, &mine, spec.record.as_deref())?;
        let subset = determinism_jobs(&all);
        let again: Vec<Job> = mine
            .iter()
            .filter(|j| subset.contains(&j.index))
            .cloned()
            .collect();
        // Each on its own: a different batch from the first run, the same episode.
        for job in &again {
            let rerun = run(p, std::slice::from_ref(job), None)?;
            if let (Some(first), Some(second)) = (
                outcomes.iter().find(|o| o.index == job.index),
                rerun.first(),
            ) {
                determinism.push(Rerun {
                    index: job.index,
                    task: job.task.id.clone(),
                    seed: job.seed,
                    digest: first.digest.clone(),
                    rerun_digest: second.digest.clone(),
                });
            }
        }
    }
    let reference_outcomes = match &reference {
        Some(r) if program.is_some() => run(&r.program, &mine, None)?,
        _ => Vec::new(),
    };
    let mut per_task = Vec::with_capacity(spec.tasks.len());
    for t in &spec.tasks {
        let n = spec.episodes.unwrap_or(t.episodes);
        per_task.push(hymes_loop::TaskProtocol {
            id: t.id.clone(),
            category: t.category.as_str().into(),
            episodes: n,
            seeds: [spec.seed, spec.seed + u64::from(n.max(1)) - 1],
            step_limit: t.step_limit,
            policy: policy.clone(),
            program: Some(program_identity.clone()),
        });
    }
    let settings = Settings {
        tasks: spec.tasks.iter().map(|t| t.id.clone()).collect(),
        episodes: spec.episodes,
        seed: spec.seed,
        jobs: all.len(),
        batch: base.batch,
        actor: match spec.actor {
            Actor::Expert => "expert".into(),
            Actor::Policy => "policy".into(),
        },
        trust_policy: spec.trust.is_some(),
        min_tsr: spec.min_tsr,
        min_csr: spec.min_csr,
        max_regression: spec.reference.as_ref().map(|_| spec.max_regression),
        min_gain: if spec.reference.is_some() {
            spec.min_gain
        } else {
            0.0
        },
        protocol: hymes_loop::Protocol::new(&base, spec.actor, per_task),
    };
    Ok(assemble(ReportInputs {
        program: program_identity,
        reference: reference.map(|r| r.identity),
        policy,
        settings,
        load,
        trust,
        outcomes,
        reference_outcomes,
        determinism,
        execution: Execution {
            shards: vec![spec.shard.index],
            of: spec.shard.count,
            seconds: started.elapsed().as_secs_f64(),
        },
    }))
}

/// A trace at `path` (its folder made) for the candidate's run under `config`.
fn trace_writer(
    path: &Path,
    config: &LoopConfig,
    policy: &Identity,
    program: &Identity,
) -> Result<TraceWriter, EvalError> {
    let error = |message: String| EvalError::Trace {
        path: path.to_path_buf(),
        message,
    };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| error(e.to_string()))?;
    }
    let meta = RunMeta {
        hymes_version: env!("CARGO_PKG_VERSION").into(),
        mode: Mode::Hymes,
        judge: config.judge,
        policy: policy.clone(),
        program: Some(program.clone()),
        settings: config.settings(),
    };
    TraceWriter::create(path, &meta).map_err(|e| error(e.to_string()))
}
