//! `hymes run` and `hymes bench`: the closed HyMeS loop on the built-in arena.
//!
//! `run` plays one task's episodes, with a program (the bundled one serving the task unless
//! `--program` names another), `--baseline` (the same policy, unsteered), `--oracle` (the
//! program with the oracle judge deciding its stage events) or `--arm NAME` (any arm). `bench`
//! plays every task under each arm (`--arms`: baseline, hymes, hymes-prompted, hierarchical,
//! oracle) with the same weights and prints the paper's Table 1 with the prompted extension, its
//! memoryless baseline and the oracle arm as the motor ceiling; `--ablation` prints Table 3 and `--generalisation`
//! the configurations absent from the demonstrations. The runs, tables, task sets and bundled
//! programs are hymes-eval's; this file parses arguments, draws progress bars and prints.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use hymes_arena::{ArenaSimulator, Task};
use hymes_artifact::TrustPolicy;
use hymes_eval::bench_table::{self, AblationRow, BenchReport, score};
use hymes_eval::{BenchPrograms, BenchSetup, Candidate, Variant};
use hymes_loop::record::{EpisodeOutcome, Identity, Mode, RunMeta};
use hymes_loop::{
    Actor, Arm, Backends, LoopConfig, PaceConfig, PhysicsVariation, RunSetup, Sources, VlmBackend,
    jobs,
};
use hymes_policy::AdaptiveSchedule;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

pub use hymes_eval::{Loaded, policy_for, policy_identity};

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The task id (`hymes tasks` lists them).
    #[arg(long)]
    task: String,
    /// The program component to run; default: the bundled program serving the task.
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
    /// The arm to run: baseline, hymes (the default: the task instruction throughout, the
    /// program steering through guidance), hymes-prompted (the stage's words as the prompt),
    /// hierarchical (the stage's words, the stage chosen afresh every step without memory) or
    /// oracle.
    #[arg(long, conflicts_with_all = ["baseline", "oracle"])]
    arm: Option<Arm>,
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
    /// Keypoint error scale of the simulated detector, metres: the standard deviation per axis of
    /// its per-object bias and of its time-correlated noise (0: exact positions; the missed and
    /// false detection rates still apply).
    #[arg(long, default_value_t = hymes_loop::PerceptionConfig::default().noise_m,
          value_parser = parse_noise_m, allow_hyphen_values = true)]
    keypoint_noise: f64,
    /// Share of the simulated detector's in-view sightings a step that it misses (0..1).
    #[arg(long, default_value_t = hymes_loop::PerceptionConfig::default().miss_rate,
          value_parser = parse_rate, allow_hyphen_values = true)]
    detection_miss_rate: f64,
    /// Share of steps at which the simulated detector reports an item out of view (or missed) as
    /// visible at a wrong position, per item (0..1).
    #[arg(long, default_value_t = hymes_loop::PerceptionConfig::default().false_sighting_rate,
          value_parser = parse_rate, allow_hyphen_values = true)]
    false_sighting_rate: f64,
    /// The arena's physical constants: varied (drawn per episode from its seed: button travel,
    /// the tilt that counts a pour, door travel, object sizes, +-30 %) or nominal.
    #[arg(long, default_value_t = PhysicsVariation::Varied)]
    physics: PhysicsVariation,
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

/// A rate: finite, from 0 to 1.
pub(crate) fn parse_rate(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() && (0.0..=1.0).contains(&x) => Ok(x),
        _ => Err(format!("{text:?} is not a rate (a number from 0 to 1)")),
    }
}

/// Eq. 9's `lambda0,beta,p_mid`: lambda0 and beta finite and at least 0, p_mid within 0..=1.
pub(crate) fn parse_guidance(text: &str) -> Result<AdaptiveSchedule, String> {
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
    /// Episodes per task (default: the paper's protocol per task; three times it gives
    /// intervals about 40 % narrower).
    #[arg(long, visible_alias = "episodes-per-task", value_parser = clap::value_parser!(u32).range(1..))]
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
    /// The arms to run (comma-separated): baseline (the policy alone, the task instruction),
    /// hymes (the paper's method: the task instruction throughout, the program steering through
    /// guidance, PACE judging its stages), hymes-prompted (the same, the active stage's
    /// sub-instruction as the prompt), hierarchical (hymes-prompted without memory: the stage
    /// chosen afresh every step from the observation), oracle (the program, the arena's truth
    /// judging the stages it knows: the motor ceiling). Tables show them in that order whatever
    /// the order given; the ablation runs its five variants for hymes and one row for each other
    /// arm.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "baseline,hymes,hymes-prompted,hierarchical,oracle"
    )]
    arms: Vec<Arm>,
    /// Bench this program (a component, or a packed artifact) in place of the bundled ones, on
    /// `--tasks` or, for an artifact, the tasks its manifest names (a Python program, say, beside
    /// the Rust one it ports). Not with `--ablation`, which compares bundled programs with their
    /// drafts.
    #[arg(long)]
    program: Option<PathBuf>,
    #[command(flatten)]
    common: Common,
}

/// The trust policy in `dir`, when one is given.
pub fn trust_policy(dir: Option<&Path>) -> Result<Option<TrustPolicy>> {
    dir.map(|d| TrustPolicy::from_dir(d).context("cannot load the trust policy"))
        .transpose()
}

/// The bundled program serving `task` (embedded in this binary), admitted under `trust` and
/// loaded.
pub fn bundled_program(task: &Task, trust: Option<&Path>) -> Result<Loaded> {
    let program = hymes_eval::bundled()?.serving(task)?;
    let trust = trust_policy(trust)?;
    Ok(hymes_eval::load_trusted(
        &program.candidate(),
        trust.as_ref(),
        &crate::compile_child::ChildCompiler::default(),
    )?)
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

/// Reads, admits (under `trust`) and loads a program component (trust, then load: hymes-eval's
/// [`hymes_eval::load_trusted`], compiled in a bounded child process).
pub fn load_program(path: &Path, trust: Option<&Path>) -> Result<Loaded> {
    load_candidate(path, &read_candidate(path)?, trust_policy(trust)?.as_ref())
}

/// The component at `path`, read (bounded) and named by the path as given.
fn read_candidate(path: &Path) -> Result<Candidate> {
    Ok(Candidate::new(
        path.display().to_string(),
        crate::compile_child::read_component(path)?,
    ))
}

/// [`load_program`] of a component already read from `path`, under a trust policy already read.
fn load_candidate(
    path: &Path,
    candidate: &Candidate,
    trust: Option<&TrustPolicy>,
) -> Result<Loaded> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut loaded = hymes_eval::load_trusted(
        candidate,
        trust,
        &crate::compile_child::ChildCompiler::default(),
    )?;
    // Errors name the path as given; reports and traces the file name.
    loaded.identity.name = name;
    Ok(loaded)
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
            miss_rate: common.detection_miss_rate,
            false_sighting_rate: common.false_sighting_rate,
            ..hymes_loop::PerceptionConfig::with_noise(common.keypoint_noise)
        },
        vlm: common.vlm.clone(),
        physics: common.physics,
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
    /// TSR's 95 % Wilson interval.
    tsr_95: [f64; 2],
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
    let arm = match (args.arm, args.baseline, args.oracle) {
        (Some(arm), _, _) => arm,
        (None, true, _) => Arm::Baseline,
        (None, _, true) => Arm::Oracle,
        _ => Arm::Hymes,
    };
    if arm == Arm::Hierarchical && args.record.is_some() {
        bail!(
            "the hierarchical arm cannot be recorded: a trace is replayed through the stage \
             switch (verify, vote, update), which its memoryless stage choice does not use"
        );
    }
    let mode = arm.mode();
    let loaded = match (mode, &args.program) {
        (Mode::Baseline, _) => None,
        (_, Some(path)) => Some(load_program(path, args.common.trust.as_deref())?),
        (_, None) => Some(bundled_program(&task, args.common.trust.as_deref())?),
    };
    let mut config = config(
        &args.common,
        args.record.is_some(),
        args.record.as_ref().map(|_| args.frame_every),
    );
    arm.configure(&mut config);
    let meta = RunMeta {
        hymes_version: env!("CARGO_PKG_VERSION").into(),
        mode,
        judge: config.judge,
        policy: policy.clone(),
        program: loaded.as_ref().map(|l| l.identity.clone()),
        settings: config.settings(),
    };
    let mut writer = crate::run_cmd::trace_writer(args.record.as_deref(), &meta)?;
    let simulator = ArenaSimulator::new(vec![task.clone()]).with_physics(config.physics);
    let jobs = jobs(&[task.spec()], args.episodes, args.seed);
    let bar = progress(jobs.len(), args.common.quiet, arm.as_str());
    let setup = RunSetup {
        simulator: &simulator,
        backends: Backends::standard(&policy_dir, &config),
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
        "{} {} episodes of {} in {:.1}s: CSR {:.1}  TSR {:.1} (95 % {:.1}-{:.1}){}",
        arm.as_str(),
        outcomes.len(),
        task.id,
        started.elapsed().as_secs_f64(),
        100.0 * s.csr,
        100.0 * s.tsr,
        100.0 * s.tsr_95[0],
        100.0 * s.tsr_95[1],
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
            tsr_95: s.tsr_95,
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

pub fn bench(args: BenchArgs) -> Result<ExitCode> {
    let set = match (args.generalisation, args.ablation) {
        (false, false) => hymes_eval::TaskSet::Main,
        (false, true) => hymes_eval::TaskSet::Ablation,
        (true, false) => hymes_eval::TaskSet::Generalisation,
        (true, true) => hymes_eval::TaskSet::GeneralisationAblation,
    };
    if args.program.is_some() && args.ablation {
        anyhow::bail!(
            "--program benches one program; the ablation compares each bundled program with its \
             draft: run it without --program"
        );
    }
    let mut tasks = hymes_eval::bench_tasks(set, &args.tasks)?;
    // An outside program is read once: its manifest names its tasks, then it loads.
    let outside = args
        .program
        .as_ref()
        .map(|path| Ok::<_, anyhow::Error>((path, read_candidate(path)?)))
        .transpose()?;
    if let Some((path, candidate)) = &outside
        && args.tasks.is_empty()
    {
        let manifest = candidate.manifest();
        let served = hymes_eval::tasks_for(
            &[],
            manifest.as_ref().map(|m| &m.tasks[..]),
            &path.display().to_string(),
        )?;
        tasks.retain(|t| served.contains(t));
        if tasks.is_empty() {
            anyhow::bail!(
                "{} serves no task of this table (name tasks with --tasks)",
                path.display()
            );
        }
    }
    // The policy loads before any program does (a bad folder fails fast).
    let policy_source = policy_for(args.common.policy.as_deref());
    let policy = policy_identity(&policy_source)?;
    let started = Instant::now();
    let arms = hymes_eval::in_table_order(&args.arms);
    let runs = if args.ablation {
        hymes_eval::ablation_runs(&arms)
    } else {
        hymes_eval::table_runs(&arms, args.common.pace)
    };
    // The refined programs always (the protocol names them), their drafts when a run needs them.
    let mut variants = vec![Variant::Refined];
    if runs.iter().any(|r| r.variant == Variant::Draft) {
        variants.push(Variant::Draft);
    }
    let trust = trust_policy(args.common.trust.as_deref())?;
    let programs = match &outside {
        Some((path, candidate)) => {
            BenchPrograms::single(load_candidate(path, candidate, trust.as_ref())?, &tasks)
        }
        None => BenchPrograms::from_bundled(
            hymes_eval::bundled()?,
            &tasks,
            &variants,
            trust.as_ref(),
            &crate::compile_child::ChildCompiler::default(),
        )?,
    };
    let config = config(&args.common, false, None);
    let setup = BenchSetup {
        tasks: &tasks,
        episodes: args.episodes,
        seed: args.seed,
        programs: &programs,
        policy: &policy_source,
        actor: actor(&args.common),
        config: &config,
    };
    let total = hymes_loop::jobs(
        &tasks.iter().map(Task::spec).collect::<Vec<_>>(),
        args.episodes,
        args.seed,
    )
    .len();
    let run = |arm: &hymes_eval::ArmRun| -> Result<Vec<EpisodeOutcome>> {
        let bar = progress(total, args.common.quiet, &arm.label);
        let outcomes = hymes_eval::run_arm(arm, &setup, || bar.inc(1))?;
        bar.finish_and_clear();
        Ok(outcomes)
    };
    let protocol = hymes_eval::bench_protocol(&setup, &policy).with_arms(&arms);
    if args.ablation {
        let mut rows = Vec::new();
        for r in &runs {
            let outcomes = run(r)?;
            let s = score(&outcomes);
            let steered = r.arm != Arm::Baseline;
            rows.push(AblationRow {
                variant: r.label.clone(),
                arm: r.arm,
                program: match (steered, r.variant) {
                    (false, _) => "none",
                    (true, Variant::Refined) => "refined",
                    (true, Variant::Draft) => "first draft P(0)",
                }
                .into(),
                sources: steered.then(|| r.sources.to_string()),
                episodes: outcomes.len(),
                csr: s.csr,
                tsr: s.tsr,
                tsr_95: s.tsr_95,
            });
        }
        print!("{}", bench_table::render_ablation(&rows));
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
    let mut results = Vec::with_capacity(runs.len());
    for r in &runs {
        results.push((r.arm, run(r)?));
    }
    let t = bench_table::table(&tasks, &results);
    print!("{}", bench_table::render(&t));
    print!("{}", bench_table::render_stalls(&t));
    for (arm, outcomes) in &results {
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
        results.iter().map(|(_, o)| o.len()).sum::<usize>(),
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
                Arm::Hymes => "HyMeS (task instruction, guidance)",
                Arm::HymesPrompted => "HyMeS + stage prompts (extension)",
                Arm::Hierarchical => "memoryless hierarchical (stage prompts)",
                Arm::Oracle => "oracle memory (motor ceiling)",
            },
            rgb: match arm {
                Arm::Baseline => (150, 150, 150),
                Arm::Hymes => (31, 119, 180),
                Arm::HymesPrompted => (44, 160, 44),
                Arm::Hierarchical => (188, 189, 34),
                Arm::Oracle => (255, 127, 14),
            },
        })
        .collect();
    crate::chart::bars(&chart, &series, &t.tsr_groups(), "TSR by category (%)")
        .with_context(|| format!("cannot draw {}", chart.display()))?;
    println!("chart: {}", chart.display());
    Ok(ExitCode::SUCCESS)
}

fn actor(common: &Common) -> Actor {
    if common.expert {
        Actor::Expert
    } else {
        Actor::Policy
    }
}
