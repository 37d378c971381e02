//! `hymes robot scan|calibrate|status|home|run`: a real SO-101 on a serial port (docs/so101.md).
//!
//! `run` is `hymes run`'s loop with the robot environment (hymes-robot) in place of the arena: the
//! same policy, program, envelope, PACE and traces, one episode at a time on the one arm. A real
//! arm has no ground truth, so a robot run quotes no TSR or CSR: it says how each episode ended
//! (the program's plan done, the step limit, a fault) and what the arm's safety did.

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use hymes_arena::Task;
use hymes_feetech::control_table::{MODEL_NUMBER, STS3215_MODEL};
use hymes_feetech::{Bus, BusConfig, open_serial};
use hymes_loop::record::{EpisodeOutcome, Identity, Mode, RunMeta};
use hymes_loop::{
    Actor, Arm, Backends, LoopConfig, PaceConfig, RunSetup, Sources, VlmBackend, jobs,
};
use hymes_robot::{
    Calibration, Calibrator, Guard, KeypointSource, MOTOR_NAMES, NoKeypoints, RobotConfig,
    RobotSimulator, RobotStats, SharedArm, So101, SocketKeypoints, lock,
};
use hymes_so101::{Action, HOME_RAD, MAX_STEP_RAD, tcp_position};
use serde::Serialize;

use crate::run_cmd::{bundled_program, load_program, policy_for, policy_identity};

#[derive(Debug, clap::Args)]
pub struct RobotArgs {
    #[command(subcommand)]
    command: RobotCommand,
}

// Parsed once per process: the size of the run's arguments does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, clap::Subcommand)]
enum RobotCommand {
    /// List the servos that answer on the bus (ids and model numbers).
    Scan(ScanArgs),
    /// Make a calibration file (LeRobot's format), guided: the middle pose, then every joint
    /// through its range. Steps advance on Enter (a line on stdin).
    Calibrate(CalibrateArgs),
    /// Every motor's position (ticks and radians), voltage, temperature, load and torque; the
    /// end effector's position.
    Status(ArmArgs),
    /// Move the arm to its resting pose at the envelope's speed, and hold it there.
    Home(ArmArgs),
    /// Run a task's episodes on the arm: the policy steered by the task's program (HyMeS) or
    /// unsteered (--baseline).
    Run(RunArgs),
}

/// The serial bus.
#[derive(Debug, Clone, clap::Args)]
struct PortArgs {
    /// The serial port of the arm's servo bus (e.g. /dev/ttyACM0).
    #[arg(long)]
    port: String,
    #[arg(long, default_value_t = 1_000_000)]
    baud: u32,
    /// How long a servo's answer may take, ms.
    #[arg(long, default_value_t = 50)]
    timeout_ms: u64,
    /// Tries of a transaction whose answer is lost or damaged.
    #[arg(long, default_value_t = 3)]
    attempts: u32,
}

impl PortArgs {
    fn open(&self) -> Result<Bus> {
        let transport = open_serial(&self.port, self.baud)?;
        Ok(Bus::new(
            transport,
            BusConfig {
                timeout: Duration::from_millis(self.timeout_ms.max(1)),
                attempts: self.attempts.max(1),
            },
        ))
    }
}

#[derive(Debug, clap::Args)]
struct ScanArgs {
    #[command(flatten)]
    port: PortArgs,
    /// The highest id to ping.
    #[arg(long, default_value_t = 12)]
    max_id: u8,
}

#[derive(Debug, clap::Args)]
struct CalibrateArgs {
    #[command(flatten)]
    port: PortArgs,
    /// Where to write the calibration (LeRobot's JSON).
    #[arg(long)]
    output: PathBuf,
    /// The servo ids in joint order (shoulder_pan .. gripper).
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5,6")]
    ids: Vec<u8>,
}

/// An arm: its bus and calibration.
#[derive(Debug, Clone, clap::Args)]
struct ArmArgs {
    #[command(flatten)]
    port: PortArgs,
    /// The arm's calibration: LeRobot's file (e.g.
    /// ~/.cache/huggingface/lerobot/calibration/robots/so101_follower/<id>.json) or one from
    /// `hymes robot calibrate`.
    #[arg(long)]
    calibration: PathBuf,
    /// Write the file's homing offsets and position limits to servos that hold others (torque
    /// off), instead of refusing them.
    #[arg(long)]
    write_calibration: bool,
}

impl ArmArgs {
    fn connect(&self) -> Result<So101> {
        let calibration = Calibration::load(&self.calibration)?;
        let bus = self.port.open()?;
        So101::connect(bus, calibration, self.write_calibration)
            .with_context(|| format!("cannot use the arm on {}", self.port.port))
    }
}

/// What happens to the torque when a command ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum OnExit {
    /// The arm holds where it is, torque on.
    Hold,
    /// Torque off: the arm goes limp (support it first).
    Release,
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    #[command(flatten)]
    arm: ArmArgs,
    /// The task id (`hymes tasks`; the `real-*` tasks are the paper's real-robot ones).
    #[arg(long)]
    task: String,
    /// The program component to run; default: the bundled program serving the task.
    #[arg(long, conflicts_with = "baseline")]
    program: Option<PathBuf>,
    /// Run the policy unsteered, with no program.
    #[arg(long)]
    baseline: bool,
    /// Episodes, one after the other.
    #[arg(long, default_value_t = 1)]
    episodes: u32,
    /// End each episode after at most this many rows (default: the task's own limit).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    step_limit: Option<u32>,
    /// The motor policy: a policy folder or a velocity server's ws:// address (default: the
    /// committed arena policy).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Refuse a program that is not an intact artifact signed by a key in this folder.
    #[arg(long)]
    trust: Option<PathBuf>,
    /// Which PACE evidence counts (as `hymes run --pace`).
    #[arg(long, default_value_t = Sources::ALL)]
    pace: Sources,
    /// Where VLM verdicts come from: none (default: a real arm has no simulator to answer) or
    /// openai:<url>.
    #[arg(long, default_value = "none")]
    vlm: VlmBackend,
    /// A Unix socket to listen on for a detector's keypoints (JSON lines; docs/so101.md). Without
    /// it nothing is ever in view.
    #[arg(long)]
    keypoints: Option<PathBuf>,
    #[command(flatten)]
    detector: crate::detector_args::ExtraDetectorErrors,
    /// Rows a second.
    #[arg(long, default_value_t = 30.0)]
    control_hz: f64,
    /// Largest move from the measured position a row may ask of a joint, rad (clamped beyond;
    /// LeRobot's max_relative_target).
    #[arg(long, default_value_t = Guard::default().max_relative_rad)]
    max_relative_target: f64,
    /// A row asking more than this of a joint is refused, rad.
    #[arg(long, default_value_t = Guard::default().refuse_above_rad)]
    refuse_jump: f64,
    /// Hold the arm when no row has executed for this long, ms.
    #[arg(long, default_value_t = 1000)]
    watchdog_ms: u64,
    /// Torque at the end (and after Ctrl-C).
    #[arg(long, value_enum, default_value_t = OnExit::Hold)]
    on_exit: OnExit,
    /// Write an MCAP trace of every episode.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Write the outcomes as JSON.
    #[arg(long)]
    report: Option<PathBuf>,
    /// No progress lines.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: RobotArgs) -> Result<ExitCode> {
    match args.command {
        RobotCommand::Scan(a) => scan(a),
        RobotCommand::Calibrate(a) => calibrate(a),
        RobotCommand::Status(a) => status(a),
        RobotCommand::Home(a) => home(a),
        RobotCommand::Run(a) => run_robot(a),
    }
}

fn scan(args: ScanArgs) -> Result<ExitCode> {
    let mut bus = args.port.open()?;
    let mut found = 0;
    for id in 1..=args.max_id.min(hymes_feetech::packet::MAX_ID) {
        if bus.ping(id).is_ok() {
            let model = bus.read(id, MODEL_NUMBER).map_or_else(
                |e| format!("model unreadable: {e}"),
                |m| {
                    if m == i32::from(STS3215_MODEL) {
                        format!("model {m} (STS3215)")
                    } else {
                        format!("model {m}")
                    }
                },
            );
            println!("id {id}: {model}");
            found += 1;
        }
    }
    println!(
        "{found} servo(s) answered on {} (ids 1..={})",
        args.port.port, args.max_id
    );
    Ok(if found > 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// Reads stdin lines on a thread of its own: each line (or the end of stdin) is an Enter.
fn enter_presses() -> std::sync::mpsc::Receiver<()> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let stdin = std::io::stdin();
        let mut line = String::new();
        loop {
            line.clear();
            let n = stdin.lock().read_line(&mut line).unwrap_or(0);
            if tx.send(()).is_err() || n == 0 {
                // At the end of stdin every later step goes on at once.
                while tx.send(()).is_ok() {
                    std::thread::sleep(Duration::from_millis(1));
                }
                return;
            }
        }
    });
    rx
}

fn say(text: &str) {
    println!("{text}");
    let _ = std::io::stdout().flush();
}

fn calibrate(args: CalibrateArgs) -> Result<ExitCode> {
    let ids: [u8; 6] = args.ids.as_slice().try_into().map_err(|_| {
        anyhow::anyhow!(
            "--ids takes six ids (shoulder_pan .. gripper), got {}",
            args.ids.len()
        )
    })?;
    let mut bus = args.port.open()?;
    let enter = enter_presses();
    say(&format!(
        "Calibrating the SO-101 on {}: torque goes off, the arm goes limp. Support it.",
        args.port.port
    ));
    let mut calibrator = Calibrator::begin(&mut bus, ids)?;
    say(
        "Step 1/2: pose the arm in the middle of its range (every joint mid-travel), then press Enter.",
    );
    let _ = enter.recv();
    let offsets = calibrator.record_middle(&mut bus)?;
    say(&format!("homing offsets: {offsets:?}"));
    say(
        "Step 2/2: move every joint but wrist_roll through its whole range (end to end), then \
         press Enter.",
    );
    loop {
        calibrator.sample(&mut bus)?;
        match enter.recv_timeout(Duration::from_millis(20)) {
            Ok(()) | Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
        }
    }
    calibrator.sample(&mut bus)?;
    for (name, (lo, hi)) in MOTOR_NAMES.iter().zip(calibrator.ranges()) {
        say(&format!("{name:>14}: {lo:>5} .. {hi:>5}"));
    }
    let calibration = calibrator.finish(&mut bus)?;
    if let Some(parent) = args.output.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    std::fs::write(&args.output, calibration.to_json())
        .with_context(|| format!("cannot write {}", args.output.display()))?;
    say(&format!(
        "calibration written to {} (LeRobot's format; the servos hold its offsets and limits)",
        args.output.display()
    ));
    Ok(ExitCode::SUCCESS)
}

fn ee_of(a: &Action) -> [f64; 3] {
    tcp_position(&[a[0], a[1], a[2], a[3], a[4]]).into()
}

fn status(args: ArmArgs) -> Result<ExitCode> {
    let mut arm = args.connect()?;
    let motors = arm.status()?;
    println!(
        "{:>14} {:>3} {:>6} {:>8} {:>6} {:>5} {:>7} {:>6}",
        "motor", "id", "ticks", "rad", "volts", "degC", "load%", "torque"
    );
    for m in &motors {
        println!(
            "{:>14} {:>3} {:>6} {:>8.4} {:>6.1} {:>5} {:>7.1} {:>6}",
            m.name,
            m.id,
            m.ticks,
            m.rad,
            m.voltage_v,
            m.temperature_c,
            m.load_percent,
            if m.torque_on { "on" } else { "off" }
        );
    }
    let action: Action = std::array::from_fn(|i| motors[i].rad);
    let ee = ee_of(&action);
    println!(
        "end effector (base frame): x {:.4} y {:.4} z {:.4} m; gripper opening {:.2}",
        ee[0],
        ee[1],
        ee[2],
        hymes_so101::gripper_opening(action[5])
    );
    Ok(ExitCode::SUCCESS)
}

fn home(args: ArmArgs) -> Result<ExitCode> {
    let mut arm = args.connect()?;
    let mut now = arm.read_action()?;
    let period = Duration::from_secs_f64(1.0 / 30.0);
    let mut target = now;
    target[..5].copy_from_slice(&HOME_RAD);
    for _ in 0..2000 {
        let mut row = now;
        let mut done = true;
        for i in 0..5 {
            let d = target[i] - now[i];
            if d.abs() > 1e-3 {
                done = false;
            }
            row[i] = now[i] + d.clamp(-MAX_STEP_RAD, MAX_STEP_RAD);
        }
        if done {
            break;
        }
        arm.command(&row)?;
        std::thread::sleep(period);
        now = arm.read_action()?;
    }
    arm.hold()?;
    let ee = ee_of(&arm.read_action()?);
    println!(
        "at home: joints {:?} rad; end effector x {:.3} y {:.3} z {:.3} m; holding (torque on)",
        HOME_RAD, ee[0], ee[1], ee[2]
    );
    Ok(ExitCode::SUCCESS)
}

/// The arena policy's observation from what the arm senses (the layout it was trained on).
fn arena_policy_input(p: &hymes_env::Proprio, view: &hymes_env::CameraView) -> Vec<f32> {
    hymes_arena::policy_vector(p, view).to_vec()
}

#[derive(Debug, Serialize)]
struct RobotEpisode {
    index: u32,
    ended: String,
    failure: Option<hymes_loop::record::Failure>,
    control_steps: u32,
    rows: u32,
    transitions: Vec<(u32, String)>,
    held_chunks: u32,
    clamped_chunks: u32,
}

#[derive(Debug, Serialize)]
struct RobotSafety {
    rows: u64,
    clamped_rows: u64,
    refused_rows: u64,
    watchdog_holds: u64,
    faults: Vec<String>,
    last_refusal: Option<String>,
}

impl From<RobotStats> for RobotSafety {
    fn from(s: RobotStats) -> Self {
        RobotSafety {
            rows: s.rows,
            clamped_rows: s.clamped_rows,
            refused_rows: s.refused_rows,
            watchdog_holds: s.watchdog_holds,
            faults: s.faults,
            last_refusal: s.last_refusal,
        }
    }
}

#[derive(Debug, Serialize)]
struct RobotSettings {
    port: String,
    calibration: String,
    control_hz: f64,
    max_relative_target_rad: f64,
    refuse_jump_rad: f64,
    watchdog_ms: u64,
    keypoints: String,
}

#[derive(Debug, Serialize)]
struct RobotReport<'a> {
    /// Always false: a real arm has no scorer, and the report quotes no TSR or CSR.
    ground_truth: bool,
    note: &'static str,
    protocol: hymes_loop::Protocol,
    task: &'a str,
    arm: Arm,
    mode: Mode,
    program: Option<&'a Identity>,
    policy: &'a Identity,
    robot: RobotSettings,
    episodes: Vec<RobotEpisode>,
    safety: RobotSafety,
}

const NO_GROUND_TRUTH: &str = "no ground truth: a real arm has no scorer, so TSR and CSR are not \
                               measured; each episode says how it ended";

fn run_robot(args: RunArgs) -> Result<ExitCode> {
    let Some(mut task) = Task::by_id(&args.task) else {
        bail!("no task {:?}: `hymes tasks` lists them", args.task);
    };
    if let Some(limit) = args.step_limit {
        task.step_limit = task.step_limit.min(limit);
    }
    if !(args.control_hz.is_finite() && (1.0..=200.0).contains(&args.control_hz)) {
        bail!(
            "--control-hz {} is not a rate from 1 to 200",
            args.control_hz
        );
    }
    let guard = Guard {
        max_relative_rad: args.max_relative_target,
        refuse_above_rad: args.refuse_jump,
    };
    if !(guard.max_relative_rad > 0.0 && guard.refuse_above_rad >= guard.max_relative_rad) {
        bail!("--max-relative-target must be > 0 and at most --refuse-jump");
    }
    let perception = args.detector.config()?;
    let policy_source = policy_for(args.policy.as_deref());
    let policy = policy_identity(&policy_source)?;
    let arm_kind = if args.baseline {
        Arm::Baseline
    } else {
        Arm::Hymes
    };
    let mode = arm_kind.mode();
    let loaded = match (mode, &args.program) {
        (Mode::Baseline, _) => None,
        (_, Some(path)) => Some(load_program(path, args.trust.as_deref())?),
        (_, None) => Some(bundled_program(&task, args.trust.as_deref())?),
    };
    let keypoints: Arc<dyn KeypointSource> = match &args.keypoints {
        Some(path) => Arc::new(
            SocketKeypoints::listen(path, Duration::from_millis(500))
                .with_context(|| format!("cannot listen on {}", path.display()))?,
        ),
        None => Arc::new(NoKeypoints),
    };
    let arm: SharedArm = Arc::new(Mutex::new(args.arm.connect()?));
    let stop = Arc::new(AtomicBool::new(false));
    install_ctrl_c(Arc::clone(&arm), Arc::clone(&stop), args.on_exit);
    let simulator = RobotSimulator {
        arm: Arc::clone(&arm),
        keypoints: Arc::clone(&keypoints),
        policy_input: arena_policy_input,
        config: RobotConfig {
            control_hz: args.control_hz,
            guard,
            watchdog: Duration::from_millis(args.watchdog_ms.max(10)),
        },
        stop: Arc::clone(&stop),
        stats: Arc::new(Mutex::new(RobotStats::default())),
    };
    let config = LoopConfig {
        pace: PaceConfig {
            sources: args.pace,
            ..PaceConfig::default()
        },
        perception,
        vlm: args.vlm.clone(),
        // One arm: one episode at a time.
        workers: 1,
        batch: 1,
        record_steps: args.record.is_some(),
        frame_every: None,
        ..LoopConfig::default()
    };
    let meta = RunMeta {
        hymes_version: env!("CARGO_PKG_VERSION").into(),
        mode,
        judge: config.judge,
        policy: policy.clone(),
        program: loaded.as_ref().map(|l| l.identity.clone()),
        settings: config.settings(),
    };
    let mut writer = crate::run_cmd::trace_writer(args.record.as_deref(), &meta)?;
    let jobs = jobs(&[task.spec()], Some(args.episodes.max(1)), 0);
    let setup = RunSetup {
        simulator: &simulator,
        backends: Backends::standard(&policy_source, &config),
        program: loaded.as_ref().map(|l| &l.program),
        mode,
        actor: Actor::Policy,
        config: &config,
    };
    if !args.quiet {
        println!(
            "{} on the arm at {}: {} episode(s) of {} ({} rows at most, {} Hz); Ctrl-C holds the arm",
            arm_kind.as_str(),
            args.arm.port.port,
            jobs.len(),
            task.id,
            task.step_limit,
            args.control_hz
        );
    }
    let started = Instant::now();
    let mut write_error = None;
    let outcomes = hymes_loop::run(setup, &jobs, |finished| {
        if let Some(w) = writer.as_mut().filter(|_| write_error.is_none())
            && let Err(e) = w.episode(finished)
        {
            write_error = Some(e);
        }
    });
    finish_torque(&arm, args.on_exit);
    let outcomes = outcomes?;
    if let Some(e) = write_error {
        return Err(e).context("writing the trace failed");
    }
    if let Some(w) = writer {
        w.finish().context("cannot finish the trace")?;
    }
    let stats = simulator.stats();
    println!(
        "{} {} episode(s) of {} on the arm in {:.1}s; {NO_GROUND_TRUTH}",
        arm_kind.as_str(),
        outcomes.len(),
        task.id,
        started.elapsed().as_secs_f64()
    );
    for o in &outcomes {
        println!("  {}", episode_line(o));
    }
    println!(
        "  arm: {} rows, {} clamped to the reach, {} refused, {} watchdog holds, {} faults; {}",
        stats.rows,
        stats.clamped_rows,
        stats.refused_rows,
        stats.watchdog_holds,
        stats.faults.len(),
        match args.on_exit {
            OnExit::Hold => "holding (torque on)",
            OnExit::Release => "released (torque off)",
        }
    );
    if let Some(path) = &args.report {
        let protocol = hymes_loop::Protocol::new(
            &config,
            Actor::Policy,
            vec![hymes_loop::TaskProtocol {
                id: task.id.clone(),
                category: task.category.as_str().into(),
                episodes: args.episodes.max(1),
                seeds: [0, u64::from(args.episodes.max(1)) - 1],
                step_limit: task.step_limit,
                policy: policy.clone(),
                program: loaded.as_ref().map(|l| l.identity.clone()),
            }],
        )
        .with_arms(&[arm_kind]);
        let report = RobotReport {
            ground_truth: false,
            note: NO_GROUND_TRUTH,
            protocol,
            task: &task.id,
            arm: arm_kind,
            mode,
            program: loaded.as_ref().map(|l| &l.identity),
            policy: &policy,
            robot: RobotSettings {
                port: args.arm.port.port.clone(),
                calibration: args.arm.calibration.display().to_string(),
                control_hz: args.control_hz,
                max_relative_target_rad: guard.max_relative_rad,
                refuse_jump_rad: guard.refuse_above_rad,
                watchdog_ms: args.watchdog_ms,
                keypoints: keypoints.describe(),
            },
            episodes: outcomes
                .iter()
                .map(|o| RobotEpisode {
                    index: o.index,
                    ended: o.ended.clone(),
                    failure: o.failure.clone(),
                    control_steps: o.control_steps,
                    rows: o.arena_steps,
                    transitions: o.transitions.clone(),
                    held_chunks: o.held_chunks,
                    clamped_chunks: o.clamped_chunks,
                })
                .collect(),
            safety: stats.into(),
        };
        write_json(path, &report)?;
    }
    if let Some(path) = &args.record {
        println!("trace: {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn episode_line(o: &EpisodeOutcome) -> String {
    let mut line = format!(
        "episode {}: ended by {} after {} control steps ({} rows)",
        o.index, o.ended, o.control_steps, o.arena_steps
    );
    if !o.transitions.is_empty() {
        let stages: Vec<String> = o
            .transitions
            .iter()
            .map(|(step, stage)| format!("{stage} at {step}"))
            .collect();
        line += &format!("; the program's stages: {}", stages.join(", "));
    }
    if let Some(f) = &o.failure {
        line += &format!("; {}: {}", f.kind, f.message);
    }
    line
}

/// Hold, or let go, as asked (a bus that fails now is reported, not fatal).
fn finish_torque(arm: &SharedArm, on_exit: OnExit) {
    let mut arm = lock(arm);
    let done = match on_exit {
        OnExit::Hold => arm.hold().or_else(|_| arm.hold_last()),
        OnExit::Release => arm.torque(false),
    };
    if let Err(e) = done {
        eprintln!("warning: the arm did not take the final torque setting: {e}");
    }
}

/// First Ctrl-C: the arm holds now and the episode ends at its next row. A second: the arm gets
/// its final torque setting and the process exits (130).
fn install_ctrl_c(arm: SharedArm, stop: Arc<AtomicBool>, on_exit: OnExit) {
    let presses = AtomicU32::new(0);
    let installed = ctrlc::set_handler(move || {
        if presses.fetch_add(1, Ordering::Relaxed) == 0 {
            stop.store(true, Ordering::Relaxed);
            let _ = lock(&arm).hold();
            eprintln!(
                "stopping: the arm holds; the episode ends at its next row (Ctrl-C again to exit)"
            );
        } else {
            finish_torque(&arm, on_exit);
            std::process::exit(130);
        }
    });
    if let Err(e) = installed {
        eprintln!("warning: Ctrl-C will not hold the arm: {e}");
    }
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("cannot write {}", path.display()))
}
