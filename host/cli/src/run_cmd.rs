//! `hymes run` and `hymes bench`: the closed HyMeS loop on the built-in arena.
//!
//! `run` plays one task's episodes, with a program (the task's bundled one unless `--program`
//! names another), `--baseline` (the same policy, unsteered) or `--oracle` (the program with the
//! oracle judge deciding its stage events). `bench` plays every task under each arm (`--arms`:
//! baseline, HyMeS, oracle) with the same weights and prints the paper's Table 1 with the oracle
//! arm as the motor ceiling; `--ablation` prints Table 3 and `--generalisation` the
//! configurations absent from the demonstrations.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use hymes_arena::{ArenaSimulator, Item, Task, TaskKind, registry};
use hymes_loop::record::{EpisodeOutcome, Identity, Mode, RunMeta};
use hymes_loop::{Actor, Arm, LoopConfig, PaceConfig, RunSetup, Sources, VlmBackend, jobs};
use hymes_policy::{AdaptiveSchedule, PolicySource};
use hymes_runtime::{Limits, Program};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use crate::bench_table::{self, BenchReport, score};

/// Where the bundled programs are built.
const PROGRAMS_TARGET: &str = "target/programs";

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The task id (`hymes tasks` lists them).
    #[arg(long)]
    task: String,
    /// The program component to run; default: the task's bundled program from plugins/.
    #[arg(long, conflicts_with = "baseline")]
    program: Option<PathBuf>,
    /// Run the same policy unsteered, with no program.
    #[arg(long)]
    baseline: bool,
    /// The oracle-memory arm: where the arena knows the program's stage by name, its events come
    /// from the arena's ground truth (through the stage's own k-of-w vote), not from the
    /// program's judgments (the motor ceiling).
    #[arg(long, conflicts_with = "baseline")]
    oracle: bool,
    /// Episodes (default: the task's protocol count).
    #[arg(long)]
    episodes: Option<u32>,
    /// First seed; episode k uses seed S + k.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// End each episode after at most this many arena steps (default: the task's own limit).
    /// For quick checks of a slow policy: the scores are then not the protocol's.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    step_limit: Option<u32>,
    /// Write an MCAP trace of every episode.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Render a scene frame into the trace every N control steps.
    #[arg(long, requires = "record", default_value_t = 10)]
    frame_every: u32,
    /// Write the outcomes as JSON.
    #[arg(long)]
    report: Option<PathBuf>,
    #[command(flatten)]
    common: Common,
}

/// Options `run` and `bench` share.
#[derive(Debug, Clone, clap::Args)]
pub struct Common {
    /// The motor policy: a policy folder (ONNX graphs, or a `[remote]` manifest naming a
    /// velocity server) or a server's address, ws://HOST:PORT (default: the committed arena
    /// policy).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Refuse a program that is not an intact artifact signed by a key in this folder.
    #[arg(long)]
    trust: Option<PathBuf>,
    /// Which PACE evidence counts: all (proprio, perception and vision: the program's own
    /// judgment), both (proprio + vision), proprio-only, vision-only, perception, or a comma
    /// list of proprio, perception, vision.
    #[arg(long, default_value_t = Sources::ALL)]
    pace: Sources,
    /// Where VLM verdicts come from: simulated, none, or openai:<url> (an OpenAI-compatible
    /// server, e.g. openai:http://127.0.0.1:8080/v1; model from HYMES_VLM_MODEL, bearer key from
    /// HYMES_VLM_API_KEY).
    #[arg(long, default_value = "simulated")]
    vlm: VlmBackend,
    /// Keypoint noise of the simulated detector, metres (standard deviation per axis; 0 turns it
    /// off).
    #[arg(long, default_value_t = hymes_loop::PerceptionConfig::default().noise_m,
          value_parser = parse_noise_m, allow_hyphen_values = true)]
    keypoint_noise: f64,
    /// Eq. 9's guidance schedule as `lambda0,beta,p_mid` (default: the loop's, 700,15,0.7, chosen
    /// on development seeds; see BENCHMARKS.md). For tuning on development seeds.
    #[arg(long, value_parser = parse_guidance, allow_hyphen_values = true)]
    guidance: Option<AdaptiveSchedule>,
    /// Let the arena's scripted expert move the arm instead of the policy (tests programs).
    #[arg(long)]
    expert: bool,
    /// Worker threads (default: one per core).
    #[arg(long, default_value_t = 0)]
    workers: usize,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// A noise level in metres: finite, at least 0, below a metre.
fn parse_noise_m(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() && (0.0..1.0).contains(&x) => Ok(x),
        _ => Err(format!(
            "{text:?} is not a noise level in metres (a number from 0 up to, not including, 1)"
        )),
    }
}

/// Eq. 9's `lambda0,beta,p_mid`: lambda0 and beta finite and at least 0, p_mid within 0..=1.
fn parse_guidance(text: &str) -> Result<AdaptiveSchedule, String> {
    let bad = || {
        format!(
            "{text:?} is not a guidance schedule: expected lambda0,beta,p_mid (e.g. 700,15,0.7; \
             lambda0 and beta finite and >= 0, p_mid from 0 to 1)"
        )
    };
    let parts: Vec<f64> = text
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    let [lambda0, beta, p_mid] = parts[..] else {
        return Err(bad());
    };
    let fine = |x: f64| x.is_finite() && x >= 0.0;
    if !(fine(lambda0) && fine(beta) && (0.0..=1.0).contains(&p_mid)) {
        return Err(bad());
    }
    Ok(AdaptiveSchedule {
        lambda0,
        beta,
        p_mid,
    })
}

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Write the table as JSON.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Draw the table as a bar chart (SVG); default: next to the report, else target/bench.svg.
    #[arg(long)]
    chart: Option<PathBuf>,
    /// First seed of every task.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Episodes per task (default: the paper's protocol per task).
    #[arg(long)]
    episodes: Option<u32>,
    /// Only these tasks (comma-separated ids).
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<String>,
    /// The paper's Table 3: one-shot vs refined program, vision-only vs proprio-only vs both.
    #[arg(long)]
    ablation: bool,
    /// Configurations absent from the demonstrations: counts 3 and 4, three-object transfers.
    #[arg(long)]
    generalisation: bool,
    /// The arms to run (comma-separated): baseline (the policy alone), hymes (the program, PACE
    /// judging its stages), oracle (the program, the arena's truth judging the stages it knows:
    /// the motor ceiling). Tables show them in that order whatever the order given; the ablation
    /// runs its five variants for hymes and one row each for baseline and oracle.
    #[arg(long, value_delimiter = ',', default_value = "baseline,hymes,oracle")]
    arms: Vec<Arm>,
    #[command(flatten)]
    common: Common,
}

/// The program family that serves a task (a crate in plugins/).
pub fn family(task: &Task) -> &'static str {
    match task.kind {
        TaskKind::Transfer { .. } => "transfer",
        TaskKind::Pour { .. } | TaskKind::PressCount { .. } => "counting",
        TaskKind::Microwave { .. } => "microwave",
        TaskKind::ObservePick => "observe-pick",
        TaskKind::PutBack => "put-back",
    }
}

/// The source tree's plugins/ folder: ./plugins when run from the repository, else the one this
/// binary was built from.
pub fn plugins_dir() -> Result<PathBuf> {
    let here = Path::new("plugins");
    if here.join("Cargo.toml").is_file() {
        return Ok(here.to_path_buf());
    }
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../plugins");
    if built.join("Cargo.toml").is_file() {
        return Ok(built);
    }
    bail!("cannot find the bundled programs (plugins/): run from the repository or pass --program")
}

/// Builds the plugins workspace (cargo skips what is up to date) and returns each program's
/// component by family (`transfer`, `counting-draft`, ...).
pub fn build_bundled() -> Result<BTreeMap<String, PathBuf>> {
    let dir = plugins_dir()?
        .canonicalize()
        .context("cannot resolve plugins/")?;
    // Absolute: cargo runs inside plugins/.
    let target = dir.join("..").join(PROGRAMS_TARGET);
    let built = crate::build::build_components(&dir, Some(&target), Duration::from_secs(900))
        .context("cannot build the bundled programs")?;
    let mut out = BTreeMap::new();
    for path in built {
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_string();
        if let Some(name) = stem.strip_prefix("hymes_plugin_") {
            out.insert(name.replace('_', "-"), path);
        }
    }
    Ok(out)
}

/// A loaded program and its identity.
pub struct Loaded {
    pub program: Program,
    pub identity: Identity,
}

impl std::fmt::Debug for Loaded {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Loaded")
            .field("identity", &self.identity)
            .finish_non_exhaustive()
    }
}

/// A trace writer at `record` when one is asked for, headed by `meta`.
pub fn trace_writer(
    record: Option<&Path>,
    meta: &hymes_loop::record::RunMeta,
) -> Result<Option<hymes_loop::TraceWriter>> {
    record
        .map(|path| {
            hymes_loop::TraceWriter::create(path, meta)
                .with_context(|| format!("cannot record to {}", path.display()))
        })
        .transpose()
}

/// Reads, admits (under `trust`) and loads a program component.
pub fn load_program(path: &Path, trust: Option<&Path>) -> Result<Loaded> {
    let bytes = crate::compile_child::read_component(path)?;
    if let Some(dir) = trust
        && let Err(e) = crate::artifact_cmd::admit(&bytes, dir)?
    {
        bail!("{}: refused by the trust policy: {e}", path.display());
    }
    let program = crate::compile_child::load_bounded(&bytes, Limits::default())?
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    Ok(Loaded {
        program,
        identity: Identity {
            name,
            digest: hymes_policy::policy::sha256_hex(&bytes),
        },
    })
}

/// The motor policy every task runs by default: the single committed arena policy
/// (`host/policy/assets/arena-policy`, one checkpoint for the platform as the paper's); `--policy`
/// overrides it with a folder or a velocity server's `ws://` address.
pub fn policy_for(chosen: Option<&Path>) -> PolicySource {
    match chosen {
        None => PolicySource::Folder(hymes_policy::arena_policy_dir()),
        Some(p) => match p.to_str() {
            Some(s) => PolicySource::parse(s),
            None => PolicySource::Folder(p.to_path_buf()),
        },
    }
}

/// A policy's name and digest: for a folder, the sha256 of its manifest (which pins every
/// graph's digest; a remote folder's names its server); for a server's address, of the address.
pub fn policy_identity(source: &PolicySource) -> Result<Identity> {
    let dir = match source {
        PolicySource::Url(url) => {
            return Ok(Identity {
                name: format!("remote {url}"),
                digest: hymes_policy::policy::sha256_hex(url.as_bytes()),
            });
        }
        PolicySource::Folder(dir) => dir,
    };
    let failed = |e: &dyn std::fmt::Display| {
        anyhow::anyhow!("cannot load the policy {}: {e}", dir.display())
    };
    if let Some(remote) = hymes_policy::motor::RemoteManifest::load(dir).map_err(|e| failed(&e))? {
        let text = toml::to_string(&remote).unwrap_or_default();
        return Ok(Identity {
            name: remote.name.clone(),
            digest: hymes_policy::policy::sha256_hex(text.as_bytes()),
        });
    }
    let manifest = hymes_policy::Manifest::load(dir).map_err(|e| failed(&e))?;
    Ok(Identity {
        name: manifest.name.clone(),
        digest: hymes_policy::policy::sha256_hex(manifest.to_toml().as_bytes()),
    })
}

/// What a remote policy's calls cost in a run of `wall` over `control_steps`: the round trips,
/// the server's own model time, and what the host added (the run's time less the model's:
/// transport, guidance, envelope, program calls, the simulator), per control step and as a share
/// of the model's time. `None` when no remote policy ran.
fn remote_cost(wall: std::time::Duration, control_steps: u64) -> Option<String> {
    let t = hymes_remote::totals::totals();
    if t.calls == 0 {
        return None;
    }
    let mut line = format!(
        "policy server: {} prefixes, {} velocity calls, round trips {:.2} s",
        t.prefixes,
        t.velocities,
        t.round_trip.as_secs_f64()
    );
    if t.reported == t.timed && t.model > std::time::Duration::ZERO {
        let added = wall.saturating_sub(t.model).as_secs_f64();
        let steps = control_steps.max(1) as f64;
        let transport = t.round_trip.saturating_sub(t.model).as_secs_f64();
        line += &format!(
            "; the model {:.2} s (the server's own timing), transport {:.3} ms a call; the host \
             added {:.2} s, {:.1} ms a control step, {:.2} % of the model's time",
            t.model.as_secs_f64(),
            1e3 * transport / t.calls as f64,
            added,
            1e3 * added / steps,
            100.0 * added / t.model.as_secs_f64()
        );
    } else {
        line += "; the server reports no model time (model_ms)";
    }
    Some(line)
}

fn config(common: &Common, record: bool, frame_every: Option<u32>) -> LoopConfig {
    LoopConfig {
        pace: PaceConfig {
            sources: common.pace,
            ..PaceConfig::default()
        },
        perception: hymes_loop::PerceptionConfig {
            noise_m: common.keypoint_noise,
            ..hymes_loop::PerceptionConfig::default()
        },
        vlm: common.vlm.clone(),
        workers: common.workers,
        record_steps: record,
        frame_every,
        schedule: common
            .guidance
            .unwrap_or_else(|| LoopConfig::default().schedule),
        ..LoopConfig::default()
    }
}

fn progress(total: usize, quiet: bool, label: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix:>10} [{bar:30}] {pos}/{len} episodes {elapsed} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_prefix(label.to_string());
    bar
}

#[derive(Debug, Serialize)]
struct RunReport<'a> {
    protocol: hymes_loop::Protocol,
    task: &'a str,
    arm: Arm,
    mode: Mode,
    program: Option<&'a Identity>,
    policy: &'a Identity,
    episodes: usize,
    csr: f64,
    tsr: f64,
    failures: usize,
    outcomes: &'a [EpisodeOutcome],
}

pub fn run(args: RunArgs) -> Result<ExitCode> {
    let Some(mut task) = Task::by_id(&args.task) else {
        bail!("no task {:?}: `hymes tasks` lists them", args.task);
    };
    if let Some(limit) = args.step_limit {
        task.step_limit = task.step_limit.min(limit);
    }
    let policy_dir = policy_for(args.common.policy.as_deref());
    let policy = policy_identity(&policy_dir)?;
    let arm = match (args.baseline, args.oracle) {
        (true, _) => Arm::Baseline,
        (_, true) => Arm::Oracle,
        _ => Arm::Hymes,
    };
    let mode = arm.mode();
    let loaded = match (mode, &args.program) {
        (Mode::Baseline, _) => None,
        (_, Some(path)) => Some(load_program(path, args.common.trust.as_deref())?),
        (_, None) => {
            let built = build_bundled()?;
            let path = built
                .get(family(&task))
                .with_context(|| format!("plugins/ has no `{}` program", family(&task)))?;
            Some(load_program(path, args.common.trust.as_deref())?)
        }
    };
    let mut config = config(
        &args.common,
        args.record.is_some(),
        args.record.as_ref().map(|_| args.frame_every),
    );
    config.judge = arm.judge();
    let meta = RunMeta {
        hymes_version: env!("CARGO_PKG_VERSION").into(),
        mode,
        judge: config.judge,
        policy: policy.clone(),
        program: loaded.as_ref().map(|l| l.identity.clone()),
        settings: config.settings(),
    };
    let mut writer = crate::run_cmd::trace_writer(args.record.as_deref(), &meta)?;
    let simulator = ArenaSimulator::new(vec![task.clone()]);
    let jobs = jobs(&[task.spec()], args.episodes, args.seed);
    let bar = progress(jobs.len(), args.common.quiet, arm.as_str());
    let setup = RunSetup {
        simulator: &simulator,
        policy: &policy_dir,
        program: loaded.as_ref().map(|l| &l.program),
        mode,
        actor: if args.common.expert {
            Actor::Expert
        } else {
            Actor::Policy
        },
        config: &config,
    };
    let started = Instant::now();
    let mut write_error = None;
    let outcomes = hymes_loop::run(setup, &jobs, |finished| {
        bar.inc(1);
        // Each episode is written as one segment the moment it finishes, with its index (the
        // reader puts them back in job order): none waits here for a slower one.
        if let Some(w) = writer.as_mut().filter(|_| write_error.is_none())
            && let Err(e) = w.episode(finished)
        {
            write_error = Some(e);
        }
    })?;
    bar.finish_and_clear();
    if let Some(e) = write_error {
        return Err(e).context("writing the trace failed");
    }
    if let Some(w) = writer {
        w.finish().context("cannot finish the trace")?;
    }
    let s = score(&outcomes);
    let failures = outcomes.iter().filter(|o| o.failure.is_some()).count();
    println!(
        "{} {} episodes of {} in {:.1}s: CSR {:.1}  TSR {:.1}{}",
        arm.as_str(),
        outcomes.len(),
        task.id,
        started.elapsed().as_secs_f64(),
        100.0 * s.csr,
        100.0 * s.tsr,
        if failures > 0 {
            format!("  ({failures} ended by a failure)")
        } else {
            String::new()
        }
    );
    for o in &outcomes {
        if let Some(f) = &o.failure {
            println!(
                "  seed {}: {} at control step {}: {}",
                o.seed, f.kind, f.control_step, f.message
            );
        }
    }
    let control_steps: u64 = outcomes.iter().map(|o| u64::from(o.control_steps)).sum();
    if let Some(line) = remote_cost(started.elapsed(), control_steps) {
        println!("{line}");
    }
    if let Some(path) = &args.report {
        let n = args.episodes.unwrap_or(task.episodes);
        let protocol = hymes_loop::Protocol::new(
            &config,
            setup.actor,
            vec![hymes_loop::TaskProtocol {
                id: task.id.clone(),
                category: task.category.as_str().into(),
                episodes: n,
                seeds: [args.seed, args.seed + u64::from(n.max(1)) - 1],
                step_limit: task.step_limit,
                policy: policy.clone(),
                program: loaded.as_ref().map(|l| l.identity.clone()),
            }],
        )
        .with_arms(&[arm]);
        let report = RunReport {
            protocol,
            task: &task.id,
            arm,
            mode,
            program: loaded.as_ref().map(|l| &l.identity),
            policy: &policy,
            episodes: outcomes.len(),
            csr: s.csr,
            tsr: s.tsr,
            failures,
            outcomes: &outcomes,
        };
        write_json(path, &report)?;
    }
    if let Some(path) = &args.record {
        println!("trace: {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("cannot write {}", path.display()))
}

/// One run of a comparison: a label, its arm, its program variant and PACE sources.
#[derive(Debug, Clone)]
struct ArmRun {
    label: String,
    arm: Arm,
    /// Program suffix: "" for the refined program, "-draft" for P(0).
    variant: &'static str,
    sources: Sources,
}

/// Runs `tasks` under one arm; outcomes in job order.
fn run_arm(
    arm: &ArmRun,
    tasks: &[Task],
    episodes: Option<u32>,
    seed: u64,
    programs: &BTreeMap<String, Loaded>,
    common: &Common,
) -> Result<Vec<EpisodeOutcome>> {
    let mut config = config(common, false, None);
    config.pace.sources = arm.sources;
    config.judge = arm.arm.judge();
    let actor = if common.expert {
        Actor::Expert
    } else {
        Actor::Policy
    };
    let simulator = ArenaSimulator::new(tasks.to_vec());
    let specs: Vec<_> = tasks.iter().map(Task::spec).collect();
    let all = jobs(&specs, episodes, seed);
    let bar = progress(all.len(), common.quiet, &arm.label);
    let mut outcomes = Vec::with_capacity(all.len());
    // One loop run per (program family, policy): every episode of a run shares one loaded
    // program and one policy.
    let mut groups: Vec<(&'static str, PolicySource, Vec<hymes_loop::Job>)> = Vec::new();
    for job in &all {
        let task = simulator
            .task(&job.task.id)
            .with_context(|| format!("no task {:?}", job.task.id))?;
        let fam = family(task);
        let dir = policy_for(common.policy.as_deref());
        match groups.iter_mut().find(|(f, d, _)| *f == fam && *d == dir) {
            Some((_, _, g)) => g.push(job.clone()),
            None => groups.push((fam, dir, vec![job.clone()])),
        }
    }
    for (fam, policy_dir, jobs) in &groups {
        let program = match arm.arm.mode() {
            Mode::Baseline => None,
            Mode::Hymes => {
                let key = format!("{fam}{}", arm.variant);
                Some(
                    &programs
                        .get(&key)
                        .with_context(|| format!("plugins/ has no `{key}` program"))?
                        .program,
                )
            }
        };
        let setup = RunSetup {
            simulator: &simulator,
            policy: policy_dir,
            program,
            mode: arm.arm.mode(),
            actor,
            config: &config,
        };
        outcomes.extend(hymes_loop::run(setup, jobs, |_| bar.inc(1))?);
    }
    bar.finish_and_clear();
    outcomes.sort_by_key(|o| o.index);
    Ok(outcomes)
}

/// The tasks of the generalisation table: counts 3 and 4 of every counting task and of the
/// button, three-object transfers.
fn generalisation_tasks() -> Vec<Task> {
    let mut out = Vec::new();
    for t in registry() {
        match &t.kind {
            TaskKind::Pour { .. } | TaskKind::PressCount { .. } => {
                out.push(t.with_count(3));
                out.push(t.with_count(4));
            }
            TaskKind::Transfer { objects, .. } if objects.len() == 2 => {
                let third = [
                    Item::ChocolatePudding,
                    Item::Butter,
                    Item::CreamCheese,
                    Item::Popcorn,
                ]
                .into_iter()
                .find(|i| !objects.contains(i));
                if let Some(third) = third {
                    let mut three = objects.clone();
                    three.push(third);
                    let mut task = t.with_objects(&three);
                    task.id = format!("{}-3obj", t.id);
                    out.push(task);
                }
            }
            _ => {}
        }
    }
    out
}

pub fn bench(args: BenchArgs) -> Result<ExitCode> {
    let mut tasks = if args.generalisation {
        generalisation_tasks()
    } else {
        registry()
    };
    if !args.tasks.is_empty() {
        for id in &args.tasks {
            if !tasks.iter().any(|t| &t.id == id) {
                bail!("no task {id:?} in this table: `hymes tasks` lists them");
            }
        }
        tasks.retain(|t| args.tasks.contains(&t.id));
    }
    if args.ablation && args.tasks.is_empty() {
        tasks.retain(|t| ABLATION_TASKS.contains(&t.id.as_str()));
    }
    // The policy loads before any program is built (a bad folder fails fast).
    policy_identity(&policy_for(args.common.policy.as_deref()))?;
    let started = Instant::now();
    let built = build_bundled()?;
    // Only the families the tasks use (plugins/ also holds programs for other hosts, e.g. lift
    // for `hymes serve`), each with its variants (`counting-draft`).
    let families: Vec<&str> = tasks.iter().map(family).collect();
    let mut programs = BTreeMap::new();
    for (name, path) in &built {
        let used = families.iter().any(|f| {
            name == f
                || name
                    .strip_prefix(f)
                    .is_some_and(|rest| rest.starts_with('-'))
        });
        if !used {
            continue;
        }
        programs.insert(
            name.clone(),
            load_program(path, args.common.trust.as_deref())?,
        );
    }
    let run = |arm: &ArmRun| {
        run_arm(
            arm,
            &tasks,
            args.episodes,
            args.seed,
            &programs,
            &args.common,
        )
    };
    let arms = in_table_order(&args.arms);
    let of = |label: &str, arm, variant, sources| ArmRun {
        label: label.into(),
        arm,
        variant,
        sources,
    };
    let protocol = bench_protocol(
        &tasks,
        args.episodes,
        args.seed,
        &programs,
        "",
        &args.common,
    )?
    .with_arms(&arms);
    if args.ablation {
        // Table 3's variants are HyMeS arms; the baseline and the oracle (the refined program,
        // every source, the oracle judging its stages: the ceiling) frame them when asked for.
        let mut variants = Vec::new();
        for arm in &arms {
            match arm {
                Arm::Baseline => variants.push(of("baseline", Arm::Baseline, "", Sources::ALL)),
                Arm::Hymes => variants.extend([
                    of("one-shot P(0)", Arm::Hymes, "-draft", Sources::ALL),
                    of("vision-only", Arm::Hymes, "", Sources::VISION_ONLY),
                    of("proprio-only", Arm::Hymes, "", Sources::PROPRIO_ONLY),
                    of("both", Arm::Hymes, "", Sources::BOTH),
                    of("full", Arm::Hymes, "", Sources::ALL),
                ]),
                Arm::Oracle => variants.push(of("oracle", Arm::Oracle, "", Sources::ALL)),
            }
        }
        let mut rows = Vec::new();
        for variant in &variants {
            let outcomes = run(variant)?;
            let s = score(&outcomes);
            let steered = variant.arm != Arm::Baseline;
            rows.push(AblationRow {
                variant: variant.label.clone(),
                arm: variant.arm,
                program: match (steered, variant.variant.is_empty()) {
                    (false, _) => "none",
                    (true, true) => "refined",
                    (true, false) => "first draft P(0)",
                },
                sources: steered.then(|| variant.sources.to_string()),
                episodes: outcomes.len(),
                csr: s.csr,
                tsr: s.tsr,
            });
        }
        println!(
            "{:<16} {:>4}   {:>5}  {:>5}",
            "variant", "eps", "CSR", "TSR"
        );
        for r in &rows {
            println!(
                "{:<16} {:>4}   {:5.1}  {:5.1}",
                r.variant,
                r.episodes,
                100.0 * r.csr,
                100.0 * r.tsr
            );
        }
        println!(
            "tasks: {}; {:.1}s",
            tasks
                .iter()
                .map(|t| t.id.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            started.elapsed().as_secs_f64()
        );
        if let Some(path) = &args.report {
            // The shared protocol; each row names its own arm, program variant and PACE sources.
            write_json(
                path,
                &serde_json::json!({ "protocol": protocol, "ablation": rows }),
            )?;
        }
        return Ok(ExitCode::SUCCESS);
    }
    let mut runs = Vec::with_capacity(arms.len());
    for &arm in &arms {
        let sources = match arm {
            Arm::Baseline => Sources::ALL,
            Arm::Hymes | Arm::Oracle => args.common.pace,
        };
        runs.push((arm, run(&of(arm.as_str(), arm, "", sources))?));
    }
    let t = bench_table::table(&tasks, &runs);
    print!("{}", bench_table::render(&t));
    for (arm, outcomes) in &runs {
        let failures: Vec<&EpisodeOutcome> =
            outcomes.iter().filter(|o| o.failure.is_some()).collect();
        if failures.is_empty() {
            continue;
        }
        println!(
            "{} {} episodes ended by a program failure:",
            failures.len(),
            bench_table::heading(*arm)
        );
        for o in failures.iter().take(10) {
            if let Some(f) = &o.failure {
                println!("  {} seed {}: {}: {}", o.task, o.seed, f.kind, f.message);
            }
        }
    }
    println!(
        "{} episodes in {:.1}s (seed {})",
        runs.iter().map(|(_, o)| o.len()).sum::<usize>(),
        started.elapsed().as_secs_f64(),
        args.seed
    );
    if let Some(path) = &args.report {
        write_json(
            path,
            &BenchReport {
                protocol: &protocol,
                table: &t,
            },
        )?;
        println!("report: {}", path.display());
    }
    let chart = args.chart.clone().unwrap_or_else(|| match &args.report {
        Some(r) => r.with_extension("svg"),
        None => PathBuf::from("target/bench.svg"),
    });
    let series: Vec<crate::chart::Series<'_>> = arms
        .iter()
        .map(|arm| crate::chart::Series {
            label: match arm {
                Arm::Baseline => "baseline (same policy, unsteered)",
                Arm::Hymes => "HyMeS",
                Arm::Oracle => "oracle memory (motor ceiling)",
            },
            rgb: match arm {
                Arm::Baseline => (150, 150, 150),
                Arm::Hymes => (31, 119, 180),
                Arm::Oracle => (255, 127, 14),
            },
        })
        .collect();
    crate::chart::bars(&chart, &series, &t.tsr_groups(), "TSR by category (%)")
        .with_context(|| format!("cannot draw {}", chart.display()))?;
    println!("chart: {}", chart.display());
    Ok(ExitCode::SUCCESS)
}

/// The arms asked for, each once, in the order tables show them (baseline, hymes, oracle).
fn in_table_order(arms: &[Arm]) -> Vec<Arm> {
    let mut out = arms.to_vec();
    out.sort();
    out.dedup();
    out
}

/// The protocol of a bench or run over `tasks` (rule 6): seeds, episodes, step limits, policy and
/// program digests per task, and the loop's settings.
fn bench_protocol(
    tasks: &[Task],
    episodes: Option<u32>,
    seed: u64,
    programs: &BTreeMap<String, Loaded>,
    variant: &str,
    common: &Common,
) -> Result<hymes_loop::Protocol> {
    let mut out = Vec::with_capacity(tasks.len());
    for t in tasks {
        let n = episodes.unwrap_or(t.episodes);
        out.push(hymes_loop::TaskProtocol {
            id: t.id.clone(),
            category: t.category.as_str().into(),
            episodes: n,
            seeds: [seed, seed + u64::from(n.max(1)) - 1],
            step_limit: t.step_limit,
            policy: policy_identity(&policy_for(common.policy.as_deref()))?,
            program: programs
                .get(&format!("{}{variant}", family(t)))
                .map(|l| l.identity.clone()),
        });
    }
    let actor = if common.expert {
        Actor::Expert
    } else {
        Actor::Policy
    };
    Ok(hymes_loop::Protocol::new(
        &config(common, false, None),
        actor,
        out,
    ))
}

/// Six tasks for the ablation, as the paper's Table 3 uses six: two transfers, two counting, one
/// sequence, one occlusion.
const ABLATION_TASKS: [&str; 6] = [
    "transfer-butter-cheese-plate",
    "transfer-pudding-cheese-plate",
    "count-sauce-cookies-drainer",
    "count-butter-pour-drainer",
    "sequence-butter-popcorn-basket",
    "occlusion-butter-chocolate-microwave",
];

#[derive(Debug, Serialize)]
struct AblationRow {
    variant: String,
    arm: Arm,
    /// `refined`, `first draft P(0)`, or `none` (the baseline).
    program: &'static str,
    /// PACE's sources; none for the baseline.
    sources: Option<String>,
    episodes: usize,
    csr: f64,
    tsr: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arms_run_once_each_in_table_order() {
        let asked = [Arm::Oracle, Arm::Baseline, Arm::Oracle];
        assert_eq!(in_table_order(&asked), [Arm::Baseline, Arm::Oracle]);
        assert_eq!(in_table_order(&Arm::ALL), Arm::ALL);
    }

    #[test]
    fn every_task_has_a_family() {
        for t in registry().iter().chain(&generalisation_tasks()) {
            assert!(!family(t).is_empty());
        }
        let g = generalisation_tasks();
        assert!(g.iter().any(|t| t.id.ends_with("-x3")));
        assert!(g.iter().any(|t| t.id.ends_with("-x4")));
        assert!(
            g.iter().any(
                |t| matches!(&t.kind, TaskKind::Transfer { objects, .. } if objects.len() == 3)
            )
        );
    }
}
