//! `hymes serve`: an openpi-compatible policy server whose sessions a program steers
//! (crate hymes-serve). The composition root of serving: `--policy` is opened with
//! `hymes_remote::open_policy` (one session per pool worker), the program is loaded and trusted
//! here, and both are handed to the server as values.

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use hymes_policy::PolicySource;
use hymes_serve::{ServeConfig, ServedProgram, Server};

use crate::run_cmd::{load_program, policy_for, policy_identity};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The motor policy: a policy folder (ONNX graphs, or a `[remote]` manifest naming a
    /// velocity server) or a velocity server's address, ws://HOST:PORT (LeRobot's pi0, pi0.5,
    /// SmolVLA through python/hymes-vla). `ee-delta` serves LIBERO's clients (a server must
    /// send `delta_scale_m` and `gripper` in its metadata), `joint-positions` an SO-101's.
    #[arg(long)]
    policy: PathBuf,
    /// The program component (or signed artifact) that steers every session (required unless
    /// --baseline).
    #[arg(long, required_unless_present = "baseline")]
    program: Option<PathBuf>,
    /// Serve the same policy unsteered, with no program (no memory, no constraint, lambda
    /// none): the baseline a steered run is compared with. The metadata, every reply
    /// (`hymes.mode`) and the trace say `baseline`; --program is refused with it.
    #[arg(long, conflicts_with_all = ["program", "trust", "prompt", "guidance"])]
    baseline: bool,
    /// Refuse a program that is not an intact artifact signed by a key in this folder.
    #[arg(long)]
    trust: Option<PathBuf>,
    /// The address to listen on.
    #[arg(long, default_value = "127.0.0.1")]
    host: IpAddr,
    /// The port (0: any free port; the first line printed names it).
    #[arg(long, default_value_t = 8000)]
    port: u16,
    /// Sessions served at once; a connection past it gets a text frame saying so.
    #[arg(long, default_value_t = 64)]
    max_sessions: usize,
    /// Close a session after this many seconds without a request.
    #[arg(long, default_value_t = 300.0)]
    idle_timeout_s: f64,
    /// End an episode after this many requests (a text frame; the client's next request starts
    /// a new episode). Unbounded by default.
    #[arg(long)]
    episode_requests: Option<u32>,
    /// Rows of each chunk sent back (openpi's LIBERO client executes 5 and needs at least 5).
    #[arg(long, default_value_t = 5)]
    rows: usize,
    /// What the policy is told: task (the client's prompt at every step: the paper's protocol;
    /// the default) or stage (the active stage's sub-instruction where the program gives one).
    #[arg(long)]
    prompt: Option<hymes_loop::Prompt>,
    /// Eq. 9's guidance schedule as `lambda0,beta,p_mid` (default: the loop's, 700,15,0.7, tuned
    /// on the arena's ONNX policy; another policy, a lab's VLA, may want its own: a random-weight
    /// tiny SmolVLA is steered with 100,15,0.7 in the tests).
    #[arg(long, value_parser = crate::run_cmd::parse_guidance, allow_hyphen_values = true)]
    guidance: Option<hymes_policy::AdaptiveSchedule>,
    /// Require `Authorization: Api-Key <key>`, the key read from this environment variable
    /// (off by default).
    #[arg(long)]
    api_key_env: Option<String>,
    /// Write a trace per session (session-<id>.mcap) into this folder.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Seed of the episodes' noise streams.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The largest request frame, MiB.
    #[arg(long, default_value_t = 16)]
    max_frame_mib: usize,
    /// Policy sessions sampling at once (default: one per core).
    #[arg(long, default_value_t = 0)]
    policies: usize,
    /// Error the tracker adds to the client's keypoints, metres: a per-episode, per-object bias
    /// and a time-correlated noise of this standard deviation per axis. 0 by default (a lab's
    /// detector errs on its own); a client reporting a simulator's true positions wants the
    /// simulated detector's 0.005.
    #[arg(long, default_value_t = 0.0)]
    keypoint_noise: f64,
    /// Extra missed detections: share of in-view keypoints a step dropped (0..1; default 0).
    #[arg(long, default_value_t = 0.0, value_parser = crate::run_cmd::parse_rate,
          allow_hyphen_values = true)]
    detection_miss_rate: f64,
    /// Extra false sightings: share of steps a tracked keypoint out of view is reported visible at
    /// a wrong position (0..1; default 0).
    #[arg(long, default_value_t = 0.0, value_parser = crate::run_cmd::parse_rate,
          allow_hyphen_values = true)]
    false_sighting_rate: f64,
}

pub fn run(args: Args) -> Result<ExitCode> {
    if !(args.idle_timeout_s.is_finite() && args.idle_timeout_s > 0.0) {
        bail!(
            "--idle-timeout-s {} is not a positive number of seconds",
            args.idle_timeout_s
        );
    }
    if args.max_frame_mib == 0 || args.max_frame_mib > 1024 {
        bail!(
            "--max-frame-mib {} is out of range (1 to 1024)",
            args.max_frame_mib
        );
    }
    if !(args.keypoint_noise.is_finite() && (0.0..1.0).contains(&args.keypoint_noise)) {
        bail!(
            "--keypoint-noise {} is not a noise level in metres",
            args.keypoint_noise
        );
    }
    let api_key = match &args.api_key_env {
        None => None,
        Some(var) => {
            let key = std::env::var(var)
                .with_context(|| format!("--api-key-env {var}: the variable is not set"))?;
            if key.is_empty() {
                bail!("--api-key-env {var}: the variable is empty");
            }
            Some(key)
        }
    };
    let source: PolicySource = policy_for(Some(&args.policy));
    let policy_identity = policy_identity(&source)?;
    let program = match &args.program {
        None => None,
        Some(path) => {
            let loaded = load_program(path, args.trust.as_deref())?;
            Some(ServedProgram {
                program: loaded.program,
                identity: loaded.identity,
            })
        }
    };
    let mut config = ServeConfig::new(source.clone(), policy_identity, program);
    config.addr = SocketAddr::new(args.host, args.port);
    config.max_sessions = args.max_sessions.max(1);
    config.idle_timeout = Duration::from_secs_f64(args.idle_timeout_s);
    config.episode_requests = args.episode_requests;
    config.served.rows = args.rows.max(1);
    config.served.prompt = args.prompt.unwrap_or(hymes_loop::Prompt::Task);
    if let Some(schedule) = args.guidance {
        config.served.schedule = schedule;
    }
    config.api_key = api_key;
    config.record = args.record.clone();
    config.seed = args.seed;
    config.max_frame_bytes = args.max_frame_mib << 20;
    config.policies = args.policies;
    config.detector = hymes_env::PerceptionConfig {
        miss_rate: args.detection_miss_rate,
        false_sighting_rate: args.false_sighting_rate,
        ..hymes_env::PerceptionConfig::with_noise(args.keypoint_noise)
    };
    let server = Server::start(config)?;
    println!("hymes serve: listening on ws://{}", server.addr());
    let program = match &args.program {
        Some(p) => format!("program {}", p.display()),
        None => "baseline (no program, unsteered)".into(),
    };
    eprintln!(
        "hymes serve: policy {source}, {program}; GET http://{}/healthz; Ctrl-C stops",
        server.addr()
    );
    server.wait_for_ctrl_c();
    eprintln!("hymes serve: stopped");
    Ok(ExitCode::SUCCESS)
}
