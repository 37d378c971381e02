//! # hymes-serve: an openpi-compatible policy server that steers
//!
//! `hymes serve` speaks openpi's websocket policy protocol (the one openpi's LIBERO, ALOHA and
//! DROID runtimes and RoboMemArena's evaluation use), so a robot or a benchmark keeps its client
//! and gets steered action chunks: each connection is a session with its own program instance,
//! memory, eq. 9 schedule and PACE vote ([`hymes_loop::ServedEpisode`]).
//!
//! Per connection: an HTTP head is peeked first (`GET /healthz` answers 200 and closes; an
//! optional api key is checked on the upgrade, `Authorization: Api-Key <key>`, compared in
//! constant time), then the websocket: one binary metadata frame, then request -> reply, each
//! a msgpack map in openpi's numpy convention. A reply is `actions` (an `<f4` ndarray, rows x the
//! action dimension), `server_timing` and `hymes` (the session's state: episode, request, stage,
//! the program's counters). Anything wrong with a request is a text frame starting `hymes: ` that
//! names it (the openpi client raises it as `RuntimeError`), and that session ends; the others
//! are untouched. Past `max_sessions`, a connection gets a text frame saying so and is closed;
//! an idle session times out.
//!
//! Program and policy calls are synchronous (wasmtime, ONNX Runtime, a velocity server's
//! websocket): each request runs on tokio's blocking pool, and the policy sessions are a pool of
//! their own ([`PolicyPool`]), one per worker, each opened by the caller's [`PolicyOpener`] (the
//! CLI composes it from `hymes_remote::open_policy`: a local ONNX folder, a `[remote]` folder or
//! a `ws://` velocity server), so requests of different sessions run side by side.
//!
//! A remote policy's server failing mid-episode (closed, a timeout, an `error` reply) ends that
//! episode with a text frame starting `hymes: policy-server: ` ([`POLICY_SERVER`]); the session
//! stays open, and its next request starts a new episode, served once the server is back (the
//! remote policy reconnects on its next call). Without a program ([`ServeConfig::program`]
//! None, `hymes serve --baseline`) the same policy is served unsteered: the metadata, every
//! reply and the trace say `baseline`.

mod http;
pub mod observation;
mod session;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use hymes_loop::record::{Identity, RunMeta};
use hymes_loop::{LoopConfig, LoopSettings, ServedConfig, StageJudge};
use hymes_policy::{MotorPolicy, PolicySource, PolicySpec, SafetyEnvelope};
use hymes_remote::codec;
use hymes_runtime::Program;
use hymes_runtime::types::Memory;
use rmpv::Value;
use tokio::io::AsyncReadExt;
use tokio::net::{TcpListener, TcpStream};
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::tungstenite::{self, Message};

pub use observation::{BadRequest, Perception, RequestKeypoints, Space};

/// How the text frame that ends an episode whose policy server failed starts.
pub const POLICY_SERVER: &str = "hymes: policy-server: ";

/// Opens one session of the served policy; the pool calls it once per worker at start.
pub type PolicyOpener = Box<dyn Fn() -> Result<Box<dyn MotorPolicy>, String> + Send + Sync>;

/// The opener of what a `--policy` argument names (a local ONNX folder, a `[remote]` folder, a
/// `ws://` velocity server): [`hymes_remote::open_policy`].
pub fn opener(source: PolicySource) -> PolicyOpener {
    Box::new(move || hymes_remote::open_policy(&source).map_err(|e| e.to_string()))
}

/// The program that steers every session, with its identity.
pub struct ServedProgram {
    /// Every episode runs in a fresh instance of it.
    pub program: Program,
    pub identity: Identity,
}

impl std::fmt::Debug for ServedProgram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServedProgram")
            .field("identity", &self.identity)
            .finish_non_exhaustive()
    }
}

/// Everything `hymes serve` is started with.
pub struct ServeConfig {
    /// The policy as the user named it (a folder, a `ws://` address), for messages.
    pub policy: String,
    /// Opens the policy's sessions.
    pub open_policy: PolicyOpener,
    /// Its identity (name, digest) for the metadata and traces.
    pub policy_identity: Identity,
    /// The program that steers; None serves the policy unsteered (the baseline).
    pub program: Option<ServedProgram>,
    /// Where to listen (`127.0.0.1:8000` by default; port 0 takes any free port).
    pub addr: SocketAddr,
    /// Sessions served at once; a connection past it is refused with a text frame.
    pub max_sessions: usize,
    /// A session with no request for this long is closed (pings do not count).
    pub idle_timeout: Duration,
    /// A session whose first request has not come this long after its handshake is closed
    /// (openpi's LIBERO client builds its environment in between).
    pub first_request_timeout: Duration,
    /// Sessions served at once from one address; 0: `max_sessions`.
    pub max_sessions_per_peer: usize,
    /// Requests an episode is served before it ends (a text frame; the next request starts a
    /// new episode). None: no bound.
    pub episode_requests: Option<u32>,
    /// Clients must send `Authorization: Api-Key <key>` when set.
    pub api_key: Option<String>,
    /// Origins (`scheme://host[:port]`) whose pages may connect: a handshake with any other
    /// `Origin` header (what a browser sends, never openpi's or a robot's client) is refused, so
    /// a web page the operator visits cannot reach a server on their machine.
    pub allowed_origins: Vec<String>,
    /// The longest prompt a request may carry, bytes.
    pub max_prompt_bytes: usize,
    /// A trace per session (`session-<id>.mcap`) in this folder.
    pub record: Option<PathBuf>,
    pub served: ServedConfig,
    /// Seeds every episode's noise stream (with the session and episode numbers).
    pub seed: u64,
    /// The largest request frame, bytes.
    pub max_frame_bytes: usize,
    /// Policy sessions (requests sampled at once); 0: one per core.
    pub policies: usize,
    /// What a detector reports in view for a request (by default the client's `hymes/keypoints`).
    pub perception: Box<dyn Perception>,
    /// The tracker's settings: exact by default (a lab's detector errs on its own); a simulated
    /// detector's bias, correlated noise, misses and false sightings when a client reports a
    /// simulator's true positions.
    pub detector: hymes_env::PerceptionConfig,
    /// Every served request, for tests and logs.
    pub events: Option<std::sync::mpsc::Sender<ServeEvent>>,
}

impl std::fmt::Debug for ServeConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServeConfig")
            .field("policy", &self.policy)
            .field("addr", &self.addr)
            .field("max_sessions", &self.max_sessions)
            .finish_non_exhaustive()
    }
}

impl ServeConfig {
    /// The defaults for the policy `source` names (opened with [`opener`]) and a program (None:
    /// the baseline).
    pub fn new(
        source: PolicySource,
        policy_identity: Identity,
        program: Option<ServedProgram>,
    ) -> ServeConfig {
        ServeConfig {
            policy: source.to_string(),
            open_policy: opener(source),
            policy_identity,
            program,
            addr: SocketAddr::from(([127, 0, 0, 1], 8000)),
            max_sessions: 64,
            idle_timeout: Duration::from_secs(300),
            first_request_timeout: Duration::from_secs(120),
            max_sessions_per_peer: 0,
            episode_requests: None,
            api_key: None,
            allowed_origins: Vec::new(),
            max_prompt_bytes: DEFAULT_MAX_PROMPT_BYTES,
            record: None,
            served: ServedConfig {
                rows: 5,
                ..ServedConfig::default()
            },
            seed: 0,
            max_frame_bytes: 16 << 20,
            policies: 0,
            perception: Box::new(RequestKeypoints),
            detector: hymes_env::PerceptionConfig::exact(),
            events: None,
        }
    }
}

/// A connection's HTTP head and websocket handshake must be done within this.
pub const UPGRADE_TIMEOUT: Duration = Duration::from_secs(5);
/// A frame to a client (a reply, a reason, a close) must be taken within this, or the session is
/// dropped: a client that stops reading holds no slot.
pub const SEND_TIMEOUT: Duration = Duration::from_secs(10);

/// The longest prompt a request may carry by default, bytes (a task's words are a few dozen).
pub const DEFAULT_MAX_PROMPT_BYTES: usize = 4096;

/// One served request, as the server saw it.
#[derive(Debug, Clone)]
pub enum ServeEvent {
    Request {
        session: u64,
        /// The session's episode, from 1.
        episode: u32,
        /// The request's number in its episode, from 1.
        request: u32,
        prompt: String,
        /// Each top-level key of the request with what it held (`<f8 [8]`, `str`, ...).
        schema: Vec<(String, String)>,
        /// `observation/state` as sent.
        state: Vec<f64>,
        ee_position: [f64; 3],
        /// The active stage after this request's update, and whether the plan is done.
        stage: u32,
        plan_done: bool,
        /// Whether a constraint steered this request's chunk, and eq. 9's lambda it had.
        steered: bool,
        /// The keypoints the program saw (the tracker's, after this request's report).
        keypoints: Vec<hymes_runtime::types::Keypoint>,
        lambda: Option<f64>,
        /// Served without a program (`--baseline`).
        baseline: bool,
        memory: Arc<Memory>,
        /// The rows sent.
        actions: Vec<f64>,
    },
}

/// Why the server could not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The policy could not be opened (the opener's message).
    #[error("{0}")]
    Open(String),
    #[error("the policy {policy} cannot be served: {message}")]
    Policy { policy: String, message: String },
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot start the server's runtime: {0}")]
    Runtime(std::io::Error),
    #[error("cannot create the record folder {path}: {source}")]
    Record {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// The policy sessions requests borrow one at a time.
pub struct PolicyPool {
    free: Mutex<Vec<Box<dyn MotorPolicy>>>,
    returned: Condvar,
}

impl std::fmt::Debug for PolicyPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyPool").finish_non_exhaustive()
    }
}

impl PolicyPool {
    pub fn new(policies: Vec<Box<dyn MotorPolicy>>) -> PolicyPool {
        PolicyPool {
            free: Mutex::new(policies),
            returned: Condvar::new(),
        }
    }

    /// Runs `f` with a policy session, waiting for one to be free.
    pub fn with<R>(&self, f: impl FnOnce(&mut dyn MotorPolicy) -> R) -> R {
        let mut policy = {
            let mut free = self
                .free
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            loop {
                if let Some(p) = free.pop() {
                    break p;
                }
                free = self
                    .returned
                    .wait(free)
                    .unwrap_or_else(std::sync::PoisonError::into_inner);
            }
        };
        // Back in the pool even when `f` panics.
        struct Return<'a> {
            pool: &'a PolicyPool,
            policy: Option<Box<dyn MotorPolicy>>,
        }
        impl Drop for Return<'_> {
            fn drop(&mut self) {
                if let Some(p) = self.policy.take() {
                    self.pool
                        .free
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner)
                        .push(p);
                    self.pool.returned.notify_one();
                }
            }
        }
        let mut guard = Return {
            pool: self,
            policy: None,
        };
        let out = f(&mut *policy);
        guard.policy = Some(policy);
        out
    }
}

/// What every session shares.
pub(crate) struct Engine {
    /// The policy as the user named it.
    pub(crate) policy: String,
    /// None: the baseline.
    pub(crate) program: Option<Mutex<Program>>,
    pub(crate) spec: PolicySpec,
    pub(crate) space: Space,
    pub(crate) envelope: SafetyEnvelope,
    pub(crate) pool: PolicyPool,
    pub(crate) perception: Box<dyn Perception>,
    pub(crate) detector: hymes_env::PerceptionConfig,
    pub(crate) episode_requests: Option<u32>,
    pub(crate) served: ServedConfig,
    pub(crate) seed: u64,
    pub(crate) record: Option<PathBuf>,
    pub(crate) run_meta: RunMeta,
    pub(crate) events: Option<Mutex<std::sync::mpsc::Sender<ServeEvent>>>,
    policy_identity: Identity,
    program_identity: Option<Identity>,
    max_sessions: usize,
    max_sessions_per_peer: usize,
    peers: Mutex<std::collections::HashMap<std::net::IpAddr, usize>>,
    idle_timeout: Duration,
    first_request_timeout: Duration,
    api_key: Option<String>,
    allowed_origins: Vec<String>,
    pub(crate) max_prompt_bytes: usize,
    max_frame_bytes: usize,
    live: AtomicUsize,
    next_session: AtomicU64,
}

impl Engine {
    /// `baseline` (no program, unsteered) or `hymes`.
    pub(crate) fn mode(&self) -> hymes_loop::record::Mode {
        match self.program {
            None => hymes_loop::record::Mode::Baseline,
            Some(_) => hymes_loop::record::Mode::Hymes,
        }
    }

    /// The metadata frame a session gets on connect.
    fn metadata(&self, session: u64) -> Vec<u8> {
        codec::to_bytes(&codec::message(vec![
            ("server", Value::from("hymes")),
            ("version", Value::from(env!("CARGO_PKG_VERSION"))),
            ("session", Value::from(session)),
            (
                "policy",
                codec::message(vec![
                    ("name", Value::from(self.policy_identity.name.as_str())),
                    ("digest", Value::from(self.policy_identity.digest.as_str())),
                ]),
            ),
            (
                "program",
                self.program_identity.as_ref().map_or(Value::Nil, |p| {
                    codec::message(vec![
                        ("name", Value::from(p.name.as_str())),
                        ("digest", Value::from(p.digest.as_str())),
                    ])
                }),
            ),
            ("mode", Value::from(self.mode().as_str())),
            ("action_space", Value::from(self.space.name())),
            ("action_dim", Value::from(self.space.action_dim() as u64)),
            ("state_dim", Value::from(self.space.state_dim() as u64)),
            (
                "chunk",
                Value::from(self.served.rows.clamp(1, self.spec.horizon.max(1)) as u64),
            ),
            ("horizon", Value::from(self.spec.horizon as u64)),
            (
                "episode_requests",
                self.episode_requests.map_or(Value::Nil, Value::from),
            ),
        ]))
    }
}

/// A running server.
#[derive(Debug)]
pub struct Server {
    addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    /// Opens the policy's sessions, binds `config.addr` and starts serving on a thread of its
    /// own.
    pub fn start(config: ServeConfig) -> Result<Server, ServeError> {
        let failed = |message: String| ServeError::Policy {
            policy: config.policy.clone(),
            message,
        };
        let workers = match config.policies {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        };
        let first = (config.open_policy)().map_err(ServeError::Open)?;
        let spec = first.spec().clone();
        let space = Space::of(&spec).map_err(failed)?;
        if let Some(n) = spec.needs.state
            && n != space.state_dim()
        {
            return Err(failed(format!(
                "it reads a state of {n} numbers, the {} clients send {}",
                space.name(),
                space.state_dim()
            )));
        }
        let mut policies: Vec<Box<dyn MotorPolicy>> = Vec::with_capacity(workers);
        policies.push(first);
        for _ in 1..workers {
            let p = (config.open_policy)().map_err(ServeError::Open)?;
            if *p.spec() != spec {
                return Err(failed("its sessions serve different specs".into()));
            }
            policies.push(p);
        }
        if let Some(dir) = &config.record {
            std::fs::create_dir_all(dir).map_err(|source| ServeError::Record {
                path: dir.clone(),
                source,
            })?;
        }
        let listener =
            std::net::TcpListener::bind(config.addr).map_err(|source| ServeError::Bind {
                addr: config.addr,
                source,
            })?;
        listener
            .set_nonblocking(true)
            .map_err(ServeError::Runtime)?;
        let addr = listener.local_addr().map_err(ServeError::Runtime)?;
        let loop_config = LoopConfig {
            execute_steps: config.served.rows,
            schedule: config.served.schedule,
            options: config.served.options,
            pace: config.served.pace.clone(),
            vlm: hymes_loop::VlmBackend::None,
            ..LoopConfig::default()
        };
        let (program, program_identity) = match config.program {
            Some(p) => (Some(Mutex::new(p.program)), Some(p.identity)),
            None => (None, None),
        };
        let mode = match program {
            None => hymes_loop::record::Mode::Baseline,
            Some(_) => hymes_loop::record::Mode::Hymes,
        };
        let engine = Arc::new(Engine {
            policy: config.policy.clone(),
            program,
            envelope: space.envelope(),
            spec,
            space,
            pool: PolicyPool::new(policies),
            perception: config.perception,
            detector: config.detector,
            episode_requests: config.episode_requests,
            served: config.served,
            seed: config.seed,
            record: config.record,
            run_meta: RunMeta {
                hymes_version: env!("CARGO_PKG_VERSION").into(),
                mode,
                judge: StageJudge::Pace,
                policy: config.policy_identity.clone(),
                program: program_identity.clone(),
                settings: LoopSettings::of(&loop_config),
            },
            events: config.events.map(Mutex::new),
            policy_identity: config.policy_identity,
            program_identity,
            max_sessions: config.max_sessions.max(1),
            max_sessions_per_peer: match config.max_sessions_per_peer {
                0 => config.max_sessions.max(1),
                n => n,
            },
            peers: Mutex::new(std::collections::HashMap::new()),
            idle_timeout: config.idle_timeout,
            first_request_timeout: config.first_request_timeout,
            api_key: config.api_key,
            allowed_origins: config.allowed_origins,
            max_prompt_bytes: config.max_prompt_bytes,
            max_frame_bytes: config.max_frame_bytes,
            live: AtomicUsize::new(0),
            next_session: AtomicU64::new(1),
        });
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .max_blocking_threads(engine.max_sessions.clamp(4, 512))
            .build()
            .map_err(ServeError::Runtime)?;
        let (stop, stopped) = tokio::sync::oneshot::channel();
        let thread = std::thread::Builder::new()
            .name("hymes-serve".into())
            .spawn(move || {
                // The engine is dropped last, outside the runtime: a remote policy's connection
                // holds a runtime of its own, which tokio refuses to drop in an async context.
                let engine_kept = Arc::clone(&engine);
                runtime.block_on(async move {
                    let listener = match TcpListener::from_std(listener) {
                        Ok(l) => l,
                        Err(e) => {
                            tracing::error!("cannot listen: {e}");
                            return;
                        }
                    };
                    tokio::select! {
                        () = accept(listener, engine) => {}
                        _ = stopped => {}
                    }
                });
                runtime.shutdown_timeout(Duration::from_secs(2));
                drop(engine_kept);
            })
            .map_err(ServeError::Runtime)?;
        Ok(Server {
            addr,
            stop: Some(stop),
            thread: Some(thread),
        })
    }

    /// Where it listens.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Serves until the process gets Ctrl-C (SIGINT).
    pub fn wait_for_ctrl_c(mut self) {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build();
        if let Ok(rt) = runtime {
            let _ = rt.block_on(tokio::signal::ctrl_c());
        }
        self.shutdown();
    }

    fn shutdown(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.shutdown();
    }
}

async fn accept(listener: TcpListener, engine: Arc<Engine>) {
    loop {
        match listener.accept().await {
            Ok((stream, peer)) => {
                let _ = stream.set_nodelay(true);
                tokio::spawn(connection(stream, peer, Arc::clone(&engine)));
            }
            Err(e) => {
                // Out of descriptors and the like: wait a little rather than spin.
                tracing::warn!("accept: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
    }
}

/// Counts a live session and uncounts it when dropped.
struct Live<'a>(&'a AtomicUsize);

impl Drop for Live<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Counts a live session from one address and uncounts it when dropped.
struct FromPeer<'a> {
    peers: &'a Mutex<std::collections::HashMap<std::net::IpAddr, usize>>,
    ip: std::net::IpAddr,
}

impl Drop for FromPeer<'_> {
    fn drop(&mut self) {
        let mut peers = self
            .peers
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(n) = peers.get_mut(&self.ip) {
            *n -= 1;
            if *n == 0 {
                peers.remove(&self.ip);
            }
        }
    }
}

type Socket = tokio_tungstenite::WebSocketStream<TcpStream>;

/// Sends `message` within [`SEND_TIMEOUT`]; false when the client did not take it.
async fn send(ws: &mut Socket, message: Message) -> bool {
    matches!(
        tokio::time::timeout(SEND_TIMEOUT, ws.send(message)).await,
        Ok(Ok(()))
    )
}

async fn connection(mut stream: TcpStream, peer: SocketAddr, engine: Arc<Engine>) {
    let upgrade_by = tokio::time::Instant::now() + UPGRADE_TIMEOUT;
    let head = match http::peek_head(&stream, UPGRADE_TIMEOUT).await {
        Ok(h) => h,
        Err(e) => {
            tracing::debug!(%peer, "no request: {e}");
            return;
        }
    };
    match head {
        http::Head::Health => {
            // Without the key (when one is set) liveness only: how busy the server is is for
            // its operator.
            let body = if engine.api_key.is_some() {
                "{\"status\":\"ok\"}".to_string()
            } else {
                format!(
                    "{{\"status\":\"ok\",\"sessions\":{},\"max_sessions\":{}}}",
                    engine.live.load(Ordering::SeqCst),
                    engine.max_sessions
                )
            };
            let _ = http::respond(&mut stream, "200 OK", "application/json", &body).await;
            return;
        }
        http::Head::Other { method, path } => {
            let body = format!(
                "hymes serve: no {method} {path}: connect a websocket (openpi's protocol) or GET /healthz\n"
            );
            let _ = http::respond(&mut stream, "404 Not Found", "text/plain", &body).await;
            return;
        }
        http::Head::Websocket => {}
    }
    let key = engine.api_key.clone();
    let origins = engine.allowed_origins.clone();
    let check = move |request: &tungstenite::handshake::server::Request,
                      response: tungstenite::handshake::server::Response| {
        if let Some(origin) = request.headers().get("origin") {
            let origin = String::from_utf8_lossy(origin.as_bytes()).into_owned();
            if !origins
                .iter()
                .any(|o| o.eq_ignore_ascii_case(origin.trim()))
            {
                let shown: String = origin
                    .chars()
                    .filter(|c| !c.is_control())
                    .take(200)
                    .collect();
                let mut refused =
                    tungstenite::handshake::server::ErrorResponse::new(Some(format!(
                        "hymes: a handshake from the web page {shown:?} is refused (--allow-origin \
                     names the origins that may connect)"
                    )));
                *refused.status_mut() = tungstenite::http::StatusCode::FORBIDDEN;
                return Err(refused);
            }
        }
        match &key {
            Some(key)
                if !http::authorized(
                    request.headers().get("authorization").map(|v| v.as_bytes()),
                    key,
                ) =>
            {
                let mut refused = tungstenite::handshake::server::ErrorResponse::new(Some(
                    "hymes: missing or wrong api key (Authorization: Api-Key <key>)".into(),
                ));
                *refused.status_mut() = tungstenite::http::StatusCode::UNAUTHORIZED;
                Err(refused)
            }
            _ => Ok(response),
        }
    };
    let config = WebSocketConfig::default()
        .max_message_size(Some(engine.max_frame_bytes))
        .max_frame_size(Some(engine.max_frame_bytes));
    let handshake = tokio_tungstenite::accept_hdr_async_with_config(stream, check, Some(config));
    let mut ws = match tokio::time::timeout_at(upgrade_by, handshake).await {
        Ok(Ok(ws)) => ws,
        Ok(Err(e)) => {
            tracing::debug!(%peer, "handshake: {e}");
            return;
        }
        Err(_) => {
            tracing::debug!(%peer, "no websocket handshake within {UPGRADE_TIMEOUT:?}");
            return;
        }
    };
    // The bound on sessions.
    let now = engine.live.fetch_add(1, Ordering::SeqCst) + 1;
    let _live = Live(&engine.live);
    if now > engine.max_sessions {
        send(
            &mut ws,
            Message::text(format!(
                "hymes: too many sessions: {} are being served ({} at most); try again later",
                now - 1,
                engine.max_sessions
            )),
        )
        .await;
        let _ = tokio::time::timeout(SEND_TIMEOUT, ws.close(None)).await;
        return;
    }
    // The bound on sessions from one address.
    let ip = peer.ip();
    let from_peer = {
        let mut peers = engine
            .peers
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let n = peers.entry(ip).or_insert(0);
        *n += 1;
        *n
    };
    let _from_peer = FromPeer {
        peers: &engine.peers,
        ip,
    };
    if from_peer > engine.max_sessions_per_peer {
        send(
            &mut ws,
            Message::text(format!(
                "hymes: too many sessions from {ip}: {} are being served ({} at most from one \
                 address); try again later",
                from_peer - 1,
                engine.max_sessions_per_peer
            )),
        )
        .await;
        let _ = tokio::time::timeout(SEND_TIMEOUT, ws.close(None)).await;
        return;
    }
    let id = engine.next_session.fetch_add(1, Ordering::SeqCst);
    if !send(&mut ws, Message::binary(engine.metadata(id))).await {
        return;
    }
    tracing::info!(%peer, session = id, "session started");
    let mut session = Some(session::Session::new(id, Arc::clone(&engine)));
    // The deadline moves on a request only: pings and pongs do not keep a session alive.
    let mut deadline = tokio::time::Instant::now() + engine.first_request_timeout;
    let mut requests = 0u64;
    let why = loop {
        let next = tokio::time::timeout_at(deadline, ws.next()).await;
        let message = match next {
            Err(_) if requests == 0 => {
                send(
                    &mut ws,
                    Message::text(format!(
                        "hymes: session {id}: no request within {} s of connecting: closed",
                        engine.first_request_timeout.as_secs_f64()
                    )),
                )
                .await;
                break "no first request";
            }
            Err(_) => {
                send(
                    &mut ws,
                    Message::text(format!(
                        "hymes: session {id} idle for {} s (no request): closed",
                        engine.idle_timeout.as_secs_f64()
                    )),
                )
                .await;
                break "idle";
            }
            Ok(None) => break "client closed",
            Ok(Some(Err(tungstenite::Error::Capacity(e)))) => {
                let size = match e {
                    tungstenite::error::CapacityError::MessageTooLong { size, .. } => size,
                    _ => 0,
                };
                send(
                    &mut ws,
                    Message::text(format!(
                        "hymes: bad request: frame too large ({e}); the limit is {} bytes",
                        engine.max_frame_bytes
                    )),
                )
                .await;
                let _ = tokio::time::timeout(SEND_TIMEOUT, ws.flush()).await;
                drain(ws.get_mut(), size).await;
                break "frame too large";
            }
            Ok(Some(Err(e))) => {
                tracing::debug!(session = id, "read: {e}");
                break "connection error";
            }
            Ok(Some(Ok(m))) => m,
        };
        let bytes = match message {
            Message::Binary(b) => b,
            Message::Text(_) => {
                send(
                    &mut ws,
                    Message::text(
                        "hymes: bad request: a text frame; requests are binary msgpack frames",
                    ),
                )
                .await;
                break "text frame";
            }
            Message::Close(_) => break "client closed",
            // Pings are answered by the websocket layer; they do not move the deadline.
            _ => continue,
        };
        requests += 1;
        let Some(mut s) = session.take() else {
            break "internal error";
        };
        let worked = tokio::task::spawn_blocking(move || {
            let outcome = s.handle(&bytes);
            (s, outcome)
        })
        .await;
        let Ok((s, outcome)) = worked else {
            send(
                &mut ws,
                Message::text(format!("hymes: session {id} ended: internal error")),
            )
            .await;
            break "internal error";
        };
        session = Some(s);
        deadline = tokio::time::Instant::now() + engine.idle_timeout;
        match outcome {
            session::Outcome::Reply(reply) => {
                if !send(&mut ws, Message::binary(reply)).await {
                    break "client gone or not reading";
                }
            }
            session::Outcome::EpisodeEnded(text) => {
                if !send(&mut ws, Message::text(text)).await {
                    break "client gone or not reading";
                }
            }
            session::Outcome::Fatal(text) => {
                tracing::info!(session = id, "{text}");
                send(&mut ws, Message::text(text)).await;
                break "ended";
            }
        }
    };
    let _ = tokio::time::timeout(SEND_TIMEOUT, ws.close(None)).await;
    tracing::info!(session = id, "session closed: {why}");
    if let Some(s) = session {
        let _ = tokio::task::spawn_blocking(move || s.close(why)).await;
    }
}

/// Reads and drops what the client still sends of an oversized frame (at most `size` bytes more,
/// part of which the websocket layer has already read), so that it can finish sending and read
/// the reason: until it pauses for 200 ms, closes, or five seconds pass.
async fn drain(stream: &mut TcpStream, size: usize) {
    let mut left = size;
    let mut buf = vec![0u8; 1 << 16];
    let _ = tokio::time::timeout(Duration::from_secs(5), async {
        while left > 0 {
            match tokio::time::timeout(Duration::from_millis(200), stream.read(&mut buf)).await {
                Ok(Ok(n)) if n > 0 => left = left.saturating_sub(n),
                _ => break,
            }
        }
    })
    .await;
}
