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
    /// Sessions served at once from one address (default: --max-sessions).
    #[arg(long)]
    max_sessions_per_peer: Option<usize>,
    /// Close a session after this many seconds without a request (pings do not count).
    #[arg(long, default_value_t = 300.0)]
    idle_timeout_s: f64,
    /// Close a session whose first request has not come this many seconds after it connected
    /// (openpi's LIBERO client builds its environment in between).
    #[arg(long, default_value_t = 120.0)]
    first_request_timeout_s: f64,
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
    /// (off by default; required with a --host other than loopback).
    #[arg(long)]
    api_key_env: Option<String>,
    /// Serve on a --host other than loopback without an api key, on purpose (anyone who can
    /// reach the port can drive the robot's policy).
    #[arg(long)]
    insecure_public: bool,
    /// An origin (`https://lab.example:8443`) whose web pages may connect; a handshake with any
    /// other `Origin` header (a browser's) is refused. Repeatable; none by default.
    #[arg(long = "allow-origin", value_name = "ORIGIN")]
    allow_origins: Vec<String>,
    /// The longest prompt a request may carry, bytes.
    #[arg(long, default_value_t = hymes_serve::DEFAULT_MAX_PROMPT_BYTES)]
    max_prompt_bytes: usize,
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
    #[command(flatten)]
    detector: crate::detector_args::ExtraDetectorErrors,
}

pub fn run(args: Args) -> Result<ExitCode> {
    for (flag, s) in [
        ("--idle-timeout-s", args.idle_timeout_s),
        ("--first-request-timeout-s", args.first_request_timeout_s),
    ] {
        if !(s.is_finite() && s > 0.0 && s < 1e9) {
            bail!("{flag} {s} is not a positive number of seconds");
        }
    }
    if args.max_sessions_per_peer == Some(0) {
        bail!("--max-sessions-per-peer must be at least 1");
    }
    if args.max_frame_mib == 0 || args.max_frame_mib > 1024 {
        bail!(
            "--max-frame-mib {} is out of range (1 to 1024)",
            args.max_frame_mib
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
    if !args.host.is_loopback() && api_key.is_none() && !args.insecure_public {
        bail!(
            "--host {} is not loopback and no --api-key-env is set: anyone who can reach the port \
             could drive the policy; set --api-key-env VAR (or pass --insecure-public on purpose)",
            args.host
        );
    }
    if args.max_prompt_bytes == 0 {
        bail!("--max-prompt-bytes must be at least 1");
    }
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
    config.first_request_timeout = Duration::from_secs_f64(args.first_request_timeout_s);
    config.max_sessions_per_peer = args.max_sessions_per_peer.unwrap_or(0);
    config.episode_requests = args.episode_requests;
    config.served.rows = args.rows.max(1);
    config.served.prompt = args.prompt.unwrap_or(hymes_loop::Prompt::Task);
    if let Some(schedule) = args.guidance {
        config.served.schedule = schedule;
    }
    config.api_key = api_key;
    config.allowed_origins = args
        .allow_origins
        .iter()
        .map(|o| o.trim().trim_end_matches('/').to_string())
        .collect();
    config.max_prompt_bytes = args.max_prompt_bytes;
    config.record = args.record.clone();
    config.seed = args.seed;
    config.max_frame_bytes = args.max_frame_mib << 20;
    config.policies = args.policies;
    config.detector = args.detector.config()?;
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
