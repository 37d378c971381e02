//! `hymes validate` and `hymes merge`: the yes-or-no a CI job asks of a candidate program before any
//! robot runs it, with a reason for every check.
//!
//! Checks, each a JUnit test case: `load` (it loads and implements a supported interface), `trust`
//! (with `--trust`: intact and signed by a trusted key; otherwise skipped), `limits` (no trap or
//! limit hit in any episode, with the fuel and memory peaks), `determinism` (the first episode of
//! every task, run again on its own, gives the same digest), `scores` (TSR and CSR against
//! `--min-tsr` / `--min-csr`) and `reference` (TSR regression against `--reference` on the same
//! jobs at most `--max-regression`). Exit codes: 0 every check passed (or was skipped), 1 a check
//! failed, 2 the command could not run.
//!
//! Shards: `--shard I/N` is 1-based (`1/N` .. `N/N`, as a Slurm array's `1-N`). The job list of
//! (tasks, episodes, seed) is cut into the loop's lockstep blocks (seeds `k*batch..(k+1)*batch` of
//! one task, `batch` = [`LoopConfig::default`]'s) and block `k` (in job order) goes to shard
//! `k mod N + 1`, so every episode runs in the batch it would run in on one machine. `merge`
//! recomputes the checks from the shards' episodes: its report equals the one-machine report in
//! everything but `execution` (which shards it holds and how long they took).

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use hymes_arena::{ArenaSimulator, Task, registry};
use hymes_loop::record::{EpisodeOutcome, Identity, Mode};
use hymes_loop::{Actor, Job, LoopConfig, RunSetup, VlmBackend, jobs};
use hymes_runtime::{Limits, Program};
use serde::{Deserialize, Serialize};

use crate::run_cmd::{family, load_program, policy_identity};

#[derive(Debug, clap::Args)]
pub struct ValidateArgs {
    /// The candidate program (a component or a packed artifact).
    program: PathBuf,
    /// Tasks to run it on: comma-separated ids, or `all` for every registry task (default: the
    /// tasks of the artifact's manifest, else of the program family its file name says).
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<String>,
    /// Episodes per task (default: the task's protocol count).
    #[arg(long)]
    episodes: Option<u32>,
    /// First seed; episode k of a task uses seed S + k.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Refuse the program (check `trust` fails) unless it is an intact artifact signed by a key in
    /// this folder; the reference program must pass it too.
    #[arg(long)]
    trust: Option<PathBuf>,
    /// Lowest acceptable task success rate, 0..1.
    #[arg(long, default_value_t = 0.0)]
    min_tsr: f64,
    /// Lowest acceptable completed-stage rate, 0..1.
    #[arg(long, default_value_t = 0.0)]
    min_csr: f64,
    /// A program to compare against on the same jobs.
    #[arg(long)]
    reference: Option<PathBuf>,
    /// Largest acceptable TSR drop below the reference's, 0..1.
    #[arg(long, requires = "reference", default_value_t = 0.0)]
    max_regression: f64,
    /// Run only shard I of N (1-based: 1/N .. N/N); `hymes merge` combines the shards' reports.
    #[arg(long, value_parser = parse_shard)]
    shard: Option<Shard>,
    /// The motor policy: a policy folder (ONNX graphs, or a `[remote]` manifest naming a
    /// velocity server) or a server's address, ws://HOST:PORT (default: the committed arena
    /// policy).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Let the arena's scripted expert move the arm (tests the program, not the policy).
    #[arg(long)]
    expert: bool,
    /// Worker threads (default: one per core).
    #[arg(long, default_value_t = 0)]
    workers: usize,
    /// Where VLM verdicts come from: simulated, none, or openai:<url> (an OpenAI-compatible
    /// server; model from HYMES_VLM_MODEL, bearer key from HYMES_VLM_API_KEY). A real VLM is not
    /// deterministic: the `determinism` check then compares answers that may differ.
    #[arg(long, default_value = "simulated")]
    vlm: VlmBackend,
    /// Bound on compiling the candidate, seconds: it compiles in a child process first, killed
    /// past this (a hostile component can make compiling hang or blow up).
    #[arg(long, default_value_t = 30.0, value_parser = parse_seconds)]
    compile_timeout: f64,
    /// Bound on the memory the compiling child may take, MiB (Unix; a typical program compiles
    /// in under 32).
    #[arg(long, default_value_t = 1024, value_parser = parse_mib)]
    compile_memory: u64,
    /// Where to write the JSON report.
    #[arg(long)]
    report: PathBuf,
    /// Also write the checks as JUnit XML.
    #[arg(long)]
    junit: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// The shard reports (`hymes validate --shard I/N --report ...`), one per shard, any order.
    #[arg(required = true)]
    reports: Vec<PathBuf>,
    /// Where to write the merged JSON report.
    #[arg(long)]
    report: PathBuf,
    /// Also write the merged checks as JUnit XML.
    #[arg(long)]
    junit: Option<PathBuf>,
}

/// Shard `index` (1-based) of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

/// A positive, finite number of seconds.
fn parse_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 && x < 1e9 => Ok(x),
        _ => Err(format!("{text:?} is not a positive number of seconds")),
    }
}

fn parse_mib(text: &str) -> Result<u64, String> {
    match text.parse::<u64>() {
        Ok(x) if (1..=1 << 30).contains(&x) => Ok(x),
        _ => Err(format!("{text:?} is not a positive whole number of MiB")),
    }
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("{s:?} is not I/N (e.g. 1/4)"))?;
    let index: u32 = i
        .trim()
        .parse()
        .map_err(|_| format!("{i:?} is not a shard number"))?;
    let count: u32 = n
        .trim()
        .parse()
        .map_err(|_| format!("{n:?} is not a shard count"))?;
    if count == 0 || index == 0 || index > count {
        return Err(format!(
            "shard {index}/{count}: shards are 1-based, 1 <= I <= N"
        ));
    }
    Ok(Shard { index, count })
}

/// A check's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Pass,
    Fail,
    Skip,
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
    fn new(name: &str, status: Status, reason: impl Into<String>) -> Check {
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
    /// How the scores were made (seeds, step limits, perception, VLM, PACE, digests).
    pub protocol: hymes_loop::Protocol,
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

/// The JSON report.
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
    fn exit_code(&self) -> ExitCode {
        if self.passed {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        }
    }
}

/// The tasks `--tasks` names, or the defaults for the program.
fn pick_tasks(requested: &[String], path: &Path, bytes: &[u8]) -> Result<Vec<Task>> {
    let all = registry();
    if requested.iter().any(|t| t == "all") {
        return Ok(all);
    }
    if !requested.is_empty() {
        let mut out = Vec::new();
        for id in requested {
            let task = Task::by_id(id)
                .with_context(|| format!("no task {id:?}: `hymes tasks` lists them"))?;
            if !out.contains(&task) {
                out.push(task);
            }
        }
        return Ok(out);
    }
    // Defaults: the manifest's task ids or families, else the family the file name says
    // (`hymes_plugin_counting.wasm`, `counting.wasm`).
    let mut wanted: Vec<String> = hymes_artifact::Artifact::read(bytes)
        .ok()
        .and_then(|a| a.manifest)
        .map(|m| m.tasks)
        .unwrap_or_default();
    if let Some(stem) = path.file_stem().and_then(|s| s.to_str()) {
        let name = stem.strip_prefix("hymes_plugin_").unwrap_or(stem);
        let name = name.replace('_', "-");
        wanted.push(name.strip_suffix("-draft").unwrap_or(&name).to_string());
    }
    let out: Vec<Task> = all
        .into_iter()
        .filter(|t| wanted.iter().any(|w| *w == t.id || w == family(t)))
        .collect();
    if out.is_empty() {
        bail!(
            "cannot tell which tasks {} is for: pass --tasks <ids|all>",
            path.display()
        );
    }
    Ok(out)
}

/// The jobs of `shard`: whole blocks, block k to shard k mod N + 1. A pure function of the job
/// list (tasks, episodes, seed), the batch and the shard.
pub fn shard_jobs(all: &[Job], batch: usize, shard: Shard) -> Vec<Job> {
    let mut out: Vec<Job> = hymes_loop::blocks(all, batch.max(1))
        .into_iter()
        .enumerate()
        .filter(|(k, _)| *k as u64 % u64::from(shard.count) == u64::from(shard.index - 1))
        .flat_map(|(_, b)| b)
        .collect();
    out.sort_by_key(|j| j.index);
    out
}

/// The determinism subset: the first job of every task (of the whole validation).
fn determinism_jobs(all: &[Job]) -> Vec<u32> {
    let mut seen = BTreeSet::new();
    all.iter()
        .filter(|j| seen.insert(j.task.id.clone()))
        .map(|j| j.index)
        .collect()
}

pub fn validate(args: ValidateArgs) -> Result<ExitCode> {
    let started = Instant::now();
    let bytes = crate::compile_child::read_component(&args.program)?;
    for (flag, x) in [
        ("--min-tsr", args.min_tsr),
        ("--min-csr", args.min_csr),
        ("--max-regression", args.max_regression),
    ] {
        if !(0.0..=1.0).contains(&x) {
            bail!("{flag} {x}: a rate between 0 and 1");
        }
    }
    let tasks = pick_tasks(&args.tasks, &args.program, &bytes)?;
    // Every task runs the same policy (see `run_cmd::policy_for`); the report names the policies
    // through one identity: the sorted, distinct digests hashed together.
    let policy_of = |_: &hymes_arena::Task| crate::run_cmd::policy_for(args.policy.as_deref());
    let mut identities = Vec::new();
    for task in &tasks {
        let id = policy_identity(&policy_of(task))?;
        if !identities.contains(&id) {
            identities.push(id);
        }
    }
    identities.sort_by(|a, b| a.digest.cmp(&b.digest));
    let policy = match identities.as_slice() {
        [one] => one.clone(),
        many => Identity {
            name: many
                .iter()
                .map(|i| i.name.as_str())
                .collect::<Vec<_>>()
                .join("+"),
            digest: hymes_policy::policy::sha256_hex(
                many.iter()
                    .map(|i| i.digest.as_str())
                    .collect::<String>()
                    .as_bytes(),
            ),
        },
    };
    let reference = match &args.reference {
        Some(path) => Some(
            load_program(path, args.trust.as_deref())
                .with_context(|| format!("cannot use the reference {}", path.display()))?,
        ),
        None => None,
    };
    let program_identity = Identity {
        name: args
            .program
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        digest: hymes_policy::policy::sha256_hex(&bytes),
    };

    // trust, then load: a refused artifact is never instantiated.
    let trust = match &args.trust {
        None => Check::new(
            "trust",
            Status::Skip,
            "no --trust: the artifact's signatures were not checked",
        ),
        Some(dir) => match crate::artifact_cmd::admit(&bytes, dir)? {
            Ok(v) => Check::new(
                "trust",
                Status::Pass,
                format!(
                    "intact (digest {}) and signed by trusted key(s) {}",
                    v.digest,
                    v.signed_by.join(", ")
                ),
            ),
            Err(e) => Check::new(
                "trust",
                Status::Fail,
                format!("refused by the trust policy ({}): {e}", e.kind()),
            ),
        },
    };
    let (load, program): (Check, Option<Program>) = if trust.status == Status::Fail {
        (
            Check::new(
                "load",
                Status::Skip,
                "not loaded: the trust policy refused it",
            ),
            None,
        )
    } else {
        // Compile in a bounded child first (the bytes checked above, not the file again): a
        // candidate that hangs or blows up the compiler costs the bound, not this process.
        let bound = std::time::Duration::from_secs_f64(args.compile_timeout);
        let loaded = crate::compile_child::load_bounded_with(
            &bytes,
            Limits::default(),
            bound,
            args.compile_memory,
        )?;
        match loaded {
            Err(line) => (Check::new("load", Status::Fail, line), None),
            Ok(p) => (
                Check::new(
                    "load",
                    Status::Pass,
                    format!("loads; implements hymes:program@{}", p.info().interface),
                ),
                Some(p),
            ),
        }
    };

    let base = LoopConfig {
        workers: args.workers,
        vlm: args.vlm.clone(),
        ..LoopConfig::default()
    };
    let simulator = ArenaSimulator::new(tasks.clone());
    let specs: Vec<_> = tasks.iter().map(Task::spec).collect();
    let all = jobs(&specs, args.episodes, args.seed);
    let shard = args.shard.unwrap_or(Shard { index: 1, count: 1 });
    let mine = shard_jobs(&all, base.batch, shard);
    let actor = if args.expert {
        Actor::Expert
    } else {
        Actor::Policy
    };
    let run = |program: &Program, jobs: &[Job]| -> Result<Vec<EpisodeOutcome>> {
        if jobs.is_empty() {
            return Ok(Vec::new());
        }
        // One loop run per policy, jobs in their order.
        let mut groups: Vec<(hymes_policy::PolicySource, Vec<Job>)> = Vec::new();
        for job in jobs {
            let task = simulator
                .task(&job.task.id)
                .with_context(|| format!("no task {:?}", job.task.id))?;
            let dir = policy_of(task);
            match groups.iter_mut().find(|(d, _)| *d == dir) {
                Some((_, g)) => g.push(job.clone()),
                None => groups.push((dir, vec![job.clone()])),
            }
        }
        let mut outcomes = Vec::with_capacity(jobs.len());
        for (dir, group) in &groups {
            let setup = RunSetup {
                simulator: &simulator,
                policy: dir,
                program: Some(program),
                mode: Mode::Hymes,
                actor,
                config: &base,
            };
            outcomes.extend(hymes_loop::run(setup, group, |_| {})?);
        }
        outcomes.sort_by_key(|o| o.index);
        // Every job must have its outcome, or the checks would pass on fewer episodes.
        if let Some(j) = jobs
            .iter()
            .find(|j| !outcomes.iter().any(|o| o.index == j.index))
        {
            bail!(
                "the loop returned no outcome for {} seed {} (episode {})",
                j.task.id,
                j.seed,
                j.index
            );
        }
        Ok(outcomes)
    };
    let mut outcomes = Vec::new();
    let mut determinism = Vec::new();
    if let Some(p) = &program {
        outcomes = run(p, &mine)?;
        let subset = determinism_jobs(&all);
        let again: Vec<Job> = mine
            .iter()
            .filter(|j| subset.contains(&j.index))
            .cloned()
            .collect();
        // Each on its own: a different batch from the first run, the same episode.
        for job in &again {
            let rerun = run(p, std::slice::from_ref(job))?;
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
        Some(r) if program.is_some() => run(&r.program, &mine)?,
        _ => Vec::new(),
    };
    let settings = Settings {
        tasks: tasks.iter().map(|t| t.id.clone()).collect(),
        episodes: args.episodes,
        seed: args.seed,
        jobs: all.len(),
        batch: base.batch,
        actor: match actor {
            Actor::Expert => "expert".into(),
            Actor::Policy => "policy".into(),
        },
        trust_policy: args.trust.is_some(),
        min_tsr: args.min_tsr,
        min_csr: args.min_csr,
        max_regression: args.reference.as_ref().map(|_| args.max_regression),
        protocol: {
            let mut per_task = Vec::with_capacity(tasks.len());
            for t in &tasks {
                let n = args.episodes.unwrap_or(t.episodes);
                per_task.push(hymes_loop::TaskProtocol {
                    id: t.id.clone(),
                    category: t.category.as_str().into(),
                    episodes: n,
                    seeds: [args.seed, args.seed + u64::from(n.max(1)) - 1],
                    step_limit: t.step_limit,
                    policy: policy_identity(&policy_of(t))?,
                    program: Some(program_identity.clone()),
                });
            }
            hymes_loop::Protocol::new(&base, actor, per_task)
        },
    };
    let report = assemble(Parts {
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
            shards: vec![shard.index],
            of: shard.count,
            seconds: started.elapsed().as_secs_f64(),
        },
    });
    emit(&report, &args.report, args.junit.as_deref())?;
    Ok(report.exit_code())
}

/// A report's inputs, before the checks are computed.
struct Parts {
    program: Identity,
    reference: Option<Identity>,
    policy: Identity,
    settings: Settings,
    load: Check,
    trust: Check,
    outcomes: Vec<EpisodeOutcome>,
    reference_outcomes: Vec<EpisodeOutcome>,
    determinism: Vec<Rerun>,
    execution: Execution,
}

fn mean(xs: impl Iterator<Item = f64>) -> (usize, f64) {
    let (mut n, mut sum) = (0usize, 0.0);
    for x in xs {
        n += 1;
        sum += x;
    }
    (n, if n == 0 { 0.0 } else { sum / n as f64 })
}

fn score_of(task: &str, outcomes: &[&EpisodeOutcome], reference: &[&EpisodeOutcome]) -> TaskScore {
    let (n, csr) = mean(outcomes.iter().map(|o| o.csr));
    let (_, tsr) = mean(outcomes.iter().map(|o| o.tsr));
    let (rn, rtsr) = mean(reference.iter().map(|o| o.tsr));
    TaskScore {
        task: task.into(),
        episodes: n,
        csr,
        tsr,
        failures: outcomes.iter().filter(|o| o.failure.is_some()).count(),
        reference_tsr: (rn > 0).then_some(rtsr),
    }
}

/// The checks, computed from the inputs alone (so a merge recomputes them exactly).
fn assemble(mut p: Parts) -> Report {
    p.outcomes.sort_by_key(|o| o.index);
    p.reference_outcomes.sort_by_key(|o| o.index);
    p.determinism.sort_by_key(|r| r.index);
    let loaded = p.load.status == Status::Pass;
    let s = &p.settings;

    let mut scores: Vec<TaskScore> = s
        .tasks
        .iter()
        .map(|t| {
            let ours: Vec<&EpisodeOutcome> = p.outcomes.iter().filter(|o| &o.task == t).collect();
            let theirs: Vec<&EpisodeOutcome> = p
                .reference_outcomes
                .iter()
                .filter(|o| &o.task == t)
                .collect();
            score_of(t, &ours, &theirs)
        })
        .filter(|t| t.episodes > 0)
        .collect();
    let overall = score_of(
        "*",
        &p.outcomes.iter().collect::<Vec<_>>(),
        &p.reference_outcomes.iter().collect::<Vec<_>>(),
    );

    let limits = if !loaded {
        Check::new("limits", Status::Skip, "not run: the program did not load")
    } else {
        let fuel = p.outcomes.iter().map(|o| o.fuel_peak).max().unwrap_or(0);
        let episode = p.outcomes.iter().map(|o| o.episode_fuel).max().unwrap_or(0);
        let memory = p.outcomes.iter().map(|o| o.memory_peak).max().unwrap_or(0);
        let limits = Limits::default();
        let share = |used: u64, budget: u64| used as f64 * 100.0 / budget.max(1) as f64;
        let peaks = format!(
            "fuel peak {fuel} per call ({:.2}% of {}), {episode} per episode ({:.2}% of {}), \
             memory peak {memory} bytes",
            share(fuel, limits.fuel),
            limits.fuel,
            share(episode, limits.episode_fuel),
            limits.episode_fuel
        );
        let failed: Vec<String> = p
            .outcomes
            .iter()
            .filter_map(|o| {
                o.failure.as_ref().map(|f| {
                    format!(
                        "{} seed {} (episode {}): {} at control step {}: {}",
                        o.task, o.seed, o.index, f.kind, f.control_step, f.message
                    )
                })
            })
            .collect();
        match failed.first() {
            None => Check::new(
                "limits",
                Status::Pass,
                format!(
                    "no trap or limit hit in {} episodes; {peaks}",
                    p.outcomes.len()
                ),
            ),
            Some(first) => Check {
                name: "limits".into(),
                status: Status::Fail,
                reason: format!(
                    "{} of {} episodes ended by a program failure; first: {first}; {peaks}",
                    failed.len(),
                    p.outcomes.len()
                ),
                details: failed,
            },
        }
    };

    let determinism = if !loaded {
        Check::new(
            "determinism",
            Status::Skip,
            "not run: the program did not load",
        )
    } else if p.determinism.is_empty() {
        Check::new(
            "determinism",
            Status::Skip,
            "no determinism episode (the first of each task) in these jobs",
        )
    } else {
        let differ: Vec<String> = p
            .determinism
            .iter()
            .filter(|r| r.digest != r.rerun_digest)
            .map(|r| {
                format!(
                    "{} seed {} (episode {}): digest {} then {}",
                    r.task, r.seed, r.index, r.digest, r.rerun_digest
                )
            })
            .collect();
        let names: Vec<String> = p
            .determinism
            .iter()
            .map(|r| format!("{} seed {}", r.task, r.seed))
            .collect();
        if differ.is_empty() {
            Check::new(
                "determinism",
                Status::Pass,
                format!(
                    "the same digest when run again on its own: {}",
                    names.join(", ")
                ),
            )
        } else {
            Check {
                name: "determinism".into(),
                status: Status::Fail,
                reason: format!(
                    "{} of {} episodes differ when run again: {}",
                    differ.len(),
                    p.determinism.len(),
                    differ[0]
                ),
                details: differ,
            }
        }
    };

    let scores_check = if !loaded {
        Check::new("scores", Status::Skip, "not run: the program did not load")
    } else if overall.episodes == 0 {
        Check::new("scores", Status::Skip, "no episodes in these jobs")
    } else {
        let ok = overall.tsr >= s.min_tsr && overall.csr >= s.min_csr;
        Check {
            name: "scores".into(),
            status: if ok { Status::Pass } else { Status::Fail },
            reason: format!(
                "TSR {:.3} (min {:.3}), CSR {:.3} (min {:.3}) over {} episodes",
                overall.tsr, s.min_tsr, overall.csr, s.min_csr, overall.episodes
            ),
            details: scores
                .iter()
                .map(|t| {
                    format!(
                        "{}: TSR {:.3} CSR {:.3} over {} episodes",
                        t.task, t.tsr, t.csr, t.episodes
                    )
                })
                .collect(),
        }
    };

    let reference = match (&p.reference, s.max_regression) {
        (None, _) | (_, None) => Check::new("reference", Status::Skip, "no --reference"),
        (Some(_), Some(_)) if !loaded => Check::new(
            "reference",
            Status::Skip,
            "not run: the program did not load",
        ),
        (Some(_), Some(_)) if overall.episodes == 0 => {
            Check::new("reference", Status::Skip, "no episodes in these jobs")
        }
        (Some(r), Some(z)) => {
            let theirs = overall.reference_tsr.unwrap_or(0.0);
            let drop = theirs - overall.tsr;
            let ok = drop <= z + 1e-12;
            Check {
                name: "reference".into(),
                status: if ok { Status::Pass } else { Status::Fail },
                reason: format!(
                    "TSR {:.3} vs {:.3} for the reference {}: regression {:.3} (max {:.3})",
                    overall.tsr, theirs, r.name, drop, z
                ),
                details: scores
                    .iter()
                    .map(|t| {
                        format!(
                            "{}: TSR {:.3} vs reference {:.3}",
                            t.task,
                            t.tsr,
                            t.reference_tsr.unwrap_or(0.0)
                        )
                    })
                    .collect(),
            }
        }
    };

    scores.push(overall);
    let checks = vec![
        p.load.clone(),
        p.trust.clone(),
        limits,
        determinism,
        scores_check,
        reference,
    ];
    Report {
        hymes_version: env!("CARGO_PKG_VERSION").into(),
        passed: checks.iter().all(|c| c.status != Status::Fail),
        program: p.program,
        reference: p.reference,
        policy: p.policy,
        settings: p.settings,
        checks,
        scores,
        load: p.load,
        trust: p.trust,
        outcomes: p.outcomes,
        reference_outcomes: p.reference_outcomes,
        determinism: p.determinism,
        execution: p.execution,
    }
}

pub fn merge(args: MergeArgs) -> Result<ExitCode> {
    let mut shards: Vec<(PathBuf, Report)> = Vec::new();
    for path in &args.reports {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let report: Report = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a `hymes validate` report", path.display()))?;
        shards.push((path.clone(), report));
    }
    let Some((first_path, first)) = shards.first().cloned() else {
        bail!("no reports to merge");
    };
    let of = first.execution.of;
    let mut owner: std::collections::BTreeMap<u32, PathBuf> = Default::default();
    for (path, r) in &shards {
        let same = [
            ("shard count", r.execution.of == of),
            ("hymes version", r.hymes_version == first.hymes_version),
            ("program", r.program == first.program),
            ("reference", r.reference == first.reference),
            ("policy", r.policy == first.policy),
            ("settings", r.settings == first.settings),
        ];
        if let Some((what, _)) = same.iter().find(|(_, ok)| !ok) {
            bail!(
                "{} and {} are not shards of one validation: their {what} differ",
                first_path.display(),
                path.display()
            );
        }
        for &i in &r.execution.shards {
            if let Some(other) = owner.insert(i, path.clone()) {
                bail!(
                    "shard {i}/{of} appears twice: in {} and {}",
                    other.display(),
                    path.display()
                );
            }
        }
    }
    let missing: Vec<String> = (1..=of)
        .filter(|i| !owner.contains_key(i))
        .map(|i| format!("{i}/{of}"))
        .collect();
    if !missing.is_empty() {
        bail!(
            "incomplete: shard(s) {} missing from the reports",
            missing.join(", ")
        );
    }
    // Load and trust are the same artifact everywhere; a failure anywhere stands.
    let pick = |get: fn(&Report) -> &Check| -> Check {
        shards
            .iter()
            .map(|(_, r)| get(r))
            .find(|c| c.status == Status::Fail)
            .unwrap_or_else(|| get(&first))
            .clone()
    };
    let load = pick(|r| &r.load);
    let trust = pick(|r| &r.trust);
    let seconds = shards.iter().map(|(_, r)| r.execution.seconds).sum();
    let mut outcomes = Vec::new();
    let mut reference_outcomes = Vec::new();
    let mut determinism = Vec::new();
    for (_, r) in shards {
        outcomes.extend(r.outcomes);
        reference_outcomes.extend(r.reference_outcomes);
        determinism.extend(r.determinism);
    }
    let report = assemble(Parts {
        program: first.program,
        reference: first.reference,
        policy: first.policy,
        settings: first.settings,
        load,
        trust,
        outcomes,
        reference_outcomes,
        determinism,
        execution: Execution {
            shards: (1..=of).collect(),
            of,
            seconds,
        },
    });
    emit(&report, &args.report, args.junit.as_deref())?;
    Ok(report.exit_code())
}

/// Prints the checks, writes the report and the JUnit file.
fn emit(report: &Report, json: &Path, junit: Option<&Path>) -> Result<()> {
    for c in &report.checks {
        let tag = match c.status {
            Status::Pass => "PASS",
            Status::Fail => "FAIL",
            Status::Skip => "SKIP",
        };
        println!("{tag} {:<12} {}", c.name, c.reason);
        if c.status == Status::Fail {
            for d in c.details.iter().take(10) {
                println!("     {:<12} {d}", "");
            }
        }
    }
    let e = &report.execution;
    println!(
        "{} {}: shard(s) {} of {}, {} episodes",
        if report.passed { "passed" } else { "FAILED" },
        report.program.name,
        e.shards
            .iter()
            .map(u32::to_string)
            .collect::<Vec<_>>()
            .join(","),
        e.of,
        report.outcomes.len()
    );
    write(json, &(serde_json::to_string_pretty(report)? + "\n"))?;
    println!("report: {}", json.display());
    if let Some(path) = junit {
        write(path, &junit_xml(report))?;
        println!("junit: {}", path.display());
    }
    Ok(())
}

fn write(path: &Path, text: &str) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            // XML 1.0 forbids most control characters even escaped.
            c if (c as u32) < 0x20 && !matches!(c, '\n' | '\r' | '\t') => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

/// The checks as JUnit XML: one test suite, one test case per check.
pub fn junit_xml(report: &Report) -> String {
    let count = |s: Status| report.checks.iter().filter(|c| c.status == s).count();
    let (tests, failures, skipped) = (
        report.checks.len(),
        count(Status::Fail),
        count(Status::Skip),
    );
    let suite = xml_escape(&format!("hymes validate {}", report.program.name));
    let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        x,
        "<testsuites name=\"hymes validate\" tests=\"{tests}\" failures=\"{failures}\" \
         errors=\"0\" skipped=\"{skipped}\" time=\"{:.3}\">",
        report.execution.seconds
    );
    let _ = writeln!(
        x,
        "  <testsuite name=\"{suite}\" tests=\"{tests}\" failures=\"{failures}\" errors=\"0\" \
         skipped=\"{skipped}\" time=\"{:.3}\">",
        report.execution.seconds
    );
    for c in &report.checks {
        let _ = write!(
            x,
            "    <testcase classname=\"hymes.validate\" name=\"{}\"",
            xml_escape(&c.name)
        );
        let reason = xml_escape(&c.reason);
        match c.status {
            Status::Pass => {
                let _ = writeln!(
                    x,
                    ">\n      <system-out>{reason}</system-out>\n    </testcase>"
                );
            }
            Status::Skip => {
                let _ = writeln!(
                    x,
                    ">\n      <skipped message=\"{reason}\"/>\n    </testcase>"
                );
            }
            Status::Fail => {
                let body = xml_escape(&c.details.join("\n"));
                let _ = writeln!(
                    x,
                    ">\n      <failure message=\"{reason}\" type=\"{}\">{body}</failure>\n    </testcase>",
                    xml_escape(&c.name)
                );
            }
        }
    }
    x.push_str("  </testsuite>\n</testsuites>\n");
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_jobs_by_whole_blocks() {
        let tasks: Vec<_> = registry().iter().take(3).map(Task::spec).collect();
        let all = jobs(&tasks, Some(20), 3);
        for n in 1..=5 {
            let mut seen: Vec<u32> = Vec::new();
            for i in 1..=n {
                let part = shard_jobs(&all, 8, Shard { index: i, count: n });
                assert_eq!(part, shard_jobs(&all, 8, Shard { index: i, count: n }));
                for j in &part {
                    // The whole block is in this shard.
                    for k in &all {
                        if k.task.id == j.task.id && k.seed / 8 == j.seed / 8 {
                            assert!(part.contains(k));
                        }
                    }
                }
                seen.extend(part.iter().map(|j| j.index));
            }
            seen.sort_unstable();
            assert_eq!(seen, (0..all.len() as u32).collect::<Vec<_>>(), "n = {n}");
        }
    }

    #[test]
    fn shard_syntax_is_one_based() {
        assert_eq!(parse_shard("1/2"), Ok(Shard { index: 1, count: 2 }));
        assert_eq!(parse_shard("2/2"), Ok(Shard { index: 2, count: 2 }));
        for bad in ["0/2", "3/2", "1/0", "1", "a/b", "1/2/3"] {
            assert!(parse_shard(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn junit_escapes_reasons() {
        let check = Check::new("limits", Status::Fail, "a <b> & \"c\"");
        let report = Report {
            hymes_version: "0".into(),
            program: Identity {
                name: "p<1>.wasm".into(),
                digest: String::new(),
            },
            reference: None,
            policy: Identity {
                name: String::new(),
                digest: String::new(),
            },
            settings: Settings {
                tasks: vec![],
                episodes: None,
                seed: 0,
                jobs: 0,
                batch: 8,
                actor: "policy".into(),
                trust_policy: false,
                min_tsr: 0.0,
                min_csr: 0.0,
                max_regression: None,
                protocol: hymes_loop::Protocol::new(&LoopConfig::default(), Actor::Policy, vec![]),
            },
            passed: false,
            checks: vec![check.clone()],
            scores: vec![],
            load: check.clone(),
            trust: check,
            outcomes: vec![],
            reference_outcomes: vec![],
            determinism: vec![],
            execution: Execution {
                shards: vec![1],
                of: 1,
                seconds: 0.0,
            },
        };
        let x = junit_xml(&report);
        assert!(x.contains("a &lt;b&gt; &amp; &quot;c&quot;"), "{x}");
        assert!(x.contains("p&lt;1&gt;.wasm"), "{x}");
        assert!(!x.contains("<b>"));
    }
}
