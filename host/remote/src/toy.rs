//! A velocity server in Rust with a known field and faults on request, for tests: the loop's and
//! the client's behaviour against a server that closes mid-episode, answers nonsense or is slow,
//! without Python. (The LeRobot server is `python/hymes-vla`.)
//!
//! The field is the exact flow to one data point per episode, c = the prefix's state, widened to
//! the chunk's columns (padding 0) and repeated over the chunk's rows: under `noise-at-one`
//! u(x, t) = (x - c) / t, under `noise-at-zero` v(x, tau) = (c - x) / (1 - tau). Euler
//! integration from any noise lands on c exactly, so an unsteered chunk holds the arm where it
//! is. An `ee-delta` toy (LIBERO's shapes, [`ToyConfig::libero`]) flows to c = 0 instead: no
//! motion, the arm held by deltas of zero.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use hymes_policy::TimeConvention;
use hymes_policy::motor::CameraNeed;
use rmpv::Value;
use tokio::net::TcpListener;
use tokio_tungstenite::tungstenite::Message;

use crate::codec::{self, Array, Dtype};

/// What goes wrong, once, at a velocity request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// The connection is dropped without a reply.
    Close,
    /// The server goes away: this connection is dropped and no new one is accepted.
    Kill,
    /// The reply is not msgpack.
    Malformed,
    /// `v` has one column too few.
    WrongShape,
    /// `v` holds a NaN.
    NonFinite,
    /// An `error` reply (`internal`).
    Error,
    /// The reply comes this late.
    Slow(Duration),
    /// A reply that amplifies: 4 MB of a map of two million `"" -> nil` entries.
    Amplify,
    /// An `error` reply whose message carries terminal escapes and a forged CI annotation.
    HostileText,
}

/// A fault at the `at`-th velocity request of the server's life (1-based).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    pub at: usize,
    pub kind: FaultKind,
}

/// What the toy server serves.
#[derive(Debug, Clone, PartialEq)]
pub struct ToyConfig {
    pub chunk: usize,
    pub action_dim: usize,
    pub padded_dim: usize,
    pub steps: usize,
    pub time: TimeConvention,
    pub state_dim: usize,
    pub cameras: Vec<CameraNeed>,
    pub max_batch: usize,
    pub max_prefixes: usize,
    pub fault: Option<Fault>,
    /// `joint-positions` (the data point is the state) or `ee-delta` (the data point is 0).
    pub action_space: String,
    /// Sent in the metadata when set (an `ee-delta` server's convention).
    pub delta_scale_m: Option<f64>,
    pub gripper: Option<hymes_policy::GripperChannel>,
}

impl ToyConfig {
    /// LIBERO's shapes as a LeRobot LIBERO policy has them (what openpi's LIBERO client sends
    /// and executes): 7 `ee-delta` columns of 32 (xyz, rotation, gripper at 6, +1 closed, -1
    /// open), 1 cm a unit, the 8-number state, no camera; chunk 10.
    pub fn libero() -> Self {
        Self {
            chunk: 10,
            action_dim: 7,
            state_dim: 8,
            cameras: Vec::new(),
            action_space: "ee-delta".into(),
            delta_scale_m: Some(0.01),
            gripper: Some(hymes_policy::GripperChannel {
                index: 6,
                closed: 1.0,
                open: -1.0,
            }),
            ..Self::default()
        }
    }

    fn holds_still(&self) -> bool {
        self.action_space == "ee-delta"
    }
}

impl Default for ToyConfig {
    /// The SO-101 arena's shapes with LeRobot's padding: chunk 16 x 32 columns, 6 real.
    fn default() -> Self {
        Self {
            chunk: 16,
            action_dim: 6,
            padded_dim: 32,
            steps: 10,
            time: TimeConvention::NoiseAtOne,
            state_dim: 6,
            cameras: vec![CameraNeed {
                name: "observation.images.base".into(),
                width: 224,
                height: 224,
            }],
            max_batch: 8,
            max_prefixes: 4,
            fault: None,
            action_space: "joint-positions".into(),
            delta_scale_m: None,
            gripper: None,
        }
    }
}

/// What the server was asked.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Stats {
    pub connections: usize,
    pub prefixes: usize,
    pub velocities: usize,
    pub samples: usize,
    pub releases: usize,
    pub errors: usize,
    /// The prompts of every prefix, in order.
    pub prompts: Vec<String>,
}

struct Shared {
    config: ToyConfig,
    stats: Mutex<Stats>,
    killed: AtomicBool,
    fault_fired: AtomicBool,
}

/// A running toy server on 127.0.0.1; stops when dropped.
#[derive(Debug)]
pub struct ToyServer {
    pub url: String,
    shared: Arc<Shared>,
    stop: Option<std::sync::mpsc::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl std::fmt::Debug for Shared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shared").finish_non_exhaustive()
    }
}

impl ToyServer {
    /// Starts a server on a free port of 127.0.0.1.
    pub fn start(config: ToyConfig) -> std::io::Result<Self> {
        Self::start_at(config, SocketAddr::from(([127, 0, 0, 1], 0)))
    }

    /// Starts a server on `addr` (a server back on the port of one that was killed).
    pub fn start_at(config: ToyConfig, addr: SocketAddr) -> std::io::Result<Self> {
        let std_listener = std::net::TcpListener::bind(addr)?;
        std_listener.set_nonblocking(true)?;
        let addr: SocketAddr = std_listener.local_addr()?;
        let shared = Arc::new(Shared {
            config,
            stats: Mutex::new(Stats::default()),
            killed: AtomicBool::new(false),
            fault_fired: AtomicBool::new(false),
        });
        let (stop, stopped) = std::sync::mpsc::channel::<()>();
        let inner = shared.clone();
        let thread = std::thread::spawn(move || {
            let Ok(runtime) = tokio::runtime::Builder::new_current_thread()
                .enable_io()
                .enable_time()
                .build()
            else {
                return;
            };
            runtime.block_on(async move {
                let Ok(listener) = TcpListener::from_std(std_listener) else {
                    return;
                };
                loop {
                    if stopped.try_recv().is_ok() || inner.killed.load(Ordering::SeqCst) {
                        break;
                    }
                    let accepted =
                        tokio::time::timeout(Duration::from_millis(20), listener.accept()).await;
                    if let Ok(Ok((stream, _))) = accepted {
                        // A killed server takes no one (the listener closes within 20 ms).
                        if inner.killed.load(Ordering::SeqCst) {
                            break;
                        }
                        let shared = inner.clone();
                        tokio::spawn(async move { serve(stream, shared).await });
                    }
                }
            });
        });
        Ok(Self {
            url: format!("ws://{addr}"),
            shared,
            stop: Some(stop),
            thread: Some(thread),
        })
    }

    /// What it was asked so far.
    pub fn stats(&self) -> Stats {
        self.shared
            .stats
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// The prefix's exact data row for `state` (what an unsteered chunk converges to).
    pub fn data_row(&self, state: &[f64]) -> Vec<f64> {
        let c = &self.shared.config;
        let take = if c.holds_still() { 0 } else { c.action_dim };
        let mut row: Vec<f64> = state.iter().take(take).copied().collect();
        row.resize(c.padded_dim, 0.0);
        row
    }
}

impl Drop for ToyServer {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn stats(shared: &Shared) -> std::sync::MutexGuard<'_, Stats> {
    shared.stats.lock().unwrap_or_else(PoisonError::into_inner)
}

async fn serve(stream: tokio::net::TcpStream, shared: Arc<Shared>) {
    let Ok(mut ws) = tokio_tungstenite::accept_async(stream).await else {
        return;
    };
    stats(&shared).connections += 1;
    if ws
        .send(Message::Binary(
            codec::to_bytes(&metadata(&shared.config)).into(),
        ))
        .await
        .is_err()
    {
        return;
    }
    // Prefix id -> (batch, data rows, chunk x padded numbers a row of the batch).
    let mut prefixes: Vec<(u64, usize, Vec<f32>)> = Vec::new();
    let mut next_id = 1u64;
    while let Some(Ok(message)) = ws.next().await {
        if shared.killed.load(Ordering::SeqCst) {
            return;
        }
        let Message::Binary(bytes) = message else {
            continue;
        };
        let reply = match answer(&bytes, &shared, &mut prefixes, &mut next_id) {
            Answer::Reply(v) => codec::to_bytes(&v),
            Answer::Fault(kind, v) => match kind {
                FaultKind::Close => return,
                FaultKind::Kill => {
                    shared.killed.store(true, Ordering::SeqCst);
                    return;
                }
                FaultKind::Malformed => vec![0x82, 0xa4, 0x74],
                FaultKind::Amplify => {
                    let n: u32 = 2_000_000;
                    let mut b = vec![0xdf];
                    b.extend_from_slice(&n.to_be_bytes());
                    for _ in 0..n {
                        b.extend_from_slice(&[0xa0, 0xc0]);
                    }
                    b
                }
                FaultKind::Slow(d) => {
                    tokio::time::sleep(d).await;
                    codec::to_bytes(&v)
                }
                FaultKind::WrongShape
                | FaultKind::NonFinite
                | FaultKind::Error
                | FaultKind::HostileText => codec::to_bytes(&v),
            },
        };
        if ws.send(Message::Binary(reply.into())).await.is_err() {
            return;
        }
    }
}

enum Answer {
    Reply(Value),
    Fault(FaultKind, Value),
}

fn metadata(c: &ToyConfig) -> Value {
    let time = match c.time {
        TimeConvention::NoiseAtOne => "noise-at-one",
        TimeConvention::NoiseAtZero => "noise-at-zero",
    };
    let mut pairs = vec![
        ("type", Value::from("metadata")),
        ("protocol", Value::from(crate::client::PROTOCOL)),
        ("version", Value::from(crate::client::VERSION)),
        (
            "model",
            Value::from("hymes toy field (exact flow to the state)"),
        ),
        ("chunk", Value::from(c.chunk as u64)),
        ("action_dim", Value::from(c.action_dim as u64)),
        ("padded_dim", Value::from(c.padded_dim as u64)),
        ("steps", Value::from(c.steps as u64)),
        ("time", Value::from(time)),
        ("action_space", Value::from(c.action_space.as_str())),
        (
            "normalization",
            codec::message(vec![
                (
                    "mean",
                    Array::f32(vec![c.action_dim], &vec![0.0; c.action_dim]).to_value(),
                ),
                (
                    "std",
                    Array::f32(vec![c.action_dim], &vec![1.0; c.action_dim]).to_value(),
                ),
            ]),
        ),
        (
            "images",
            Value::Array(
                c.cameras
                    .iter()
                    .map(|cam| {
                        codec::message(vec![
                            ("name", Value::from(cam.name.as_str())),
                            ("height", Value::from(cam.height)),
                            ("width", Value::from(cam.width)),
                        ])
                    })
                    .collect(),
            ),
        ),
        ("state_dim", Value::from(c.state_dim as u64)),
        ("prompt", Value::from("text")),
        ("max_batch", Value::from(c.max_batch as u64)),
        ("max_prefixes", Value::from(c.max_prefixes as u64)),
    ];
    if let Some(s) = c.delta_scale_m {
        pairs.push(("delta_scale_m", Value::F64(s)));
    }
    if let Some(g) = c.gripper {
        pairs.push((
            "gripper",
            codec::message(vec![
                ("index", Value::from(g.index as u64)),
                ("closed", Value::F64(g.closed)),
                ("open", Value::F64(g.open)),
            ]),
        ));
    }
    codec::message(pairs)
}

fn error(seq: Option<u64>, code: &str, message: String) -> Value {
    codec::message(vec![
        ("type", Value::from("error")),
        ("seq", seq.map_or(Value::Nil, Value::from)),
        ("code", Value::from(code)),
        ("message", Value::from(message)),
    ])
}

fn answer(
    bytes: &[u8],
    shared: &Shared,
    prefixes: &mut Vec<(u64, usize, Vec<f32>)>,
    next_id: &mut u64,
) -> Answer {
    let c = &shared.config;
    let started = std::time::Instant::now();
    // The toy's own compute time, as a real server reports its model's.
    let model_ms = || {
        (
            "model_ms",
            Value::F64(started.elapsed().as_secs_f64() * 1e3),
        )
    };
    let reply = |v: Value| Answer::Reply(v);
    let map = match codec::from_bytes(bytes) {
        Ok(m) => m,
        Err(e) => {
            stats(shared).errors += 1;
            return reply(error(None, "bad-request", e.to_string()));
        }
    };
    let seq = codec::get_u64(&map, "seq").ok();
    let fail = |code: &str, message: String| {
        stats(shared).errors += 1;
        Answer::Reply(error(seq, code, message))
    };
    let Some(seq) = seq else {
        return fail("bad-request", "`seq` is missing".into());
    };
    let n = c.chunk * c.padded_dim;
    let kind = codec::get_str(&map, "type").unwrap_or("");
    match kind {
        "prefix" => {
            let state = if c.state_dim > 0 {
                match codec::get_array(&map, "state") {
                    Ok(a)
                        if a.dtype == Dtype::F32
                            && a.shape.len() == 2
                            && a.shape[1] == c.state_dim =>
                    {
                        a
                    }
                    Ok(a) => {
                        return fail(
                            "shape",
                            format!(
                                "`state` is {} {:?}, expected <f4 [B, {}]",
                                a.dtype.name(),
                                a.shape,
                                c.state_dim
                            ),
                        );
                    }
                    Err(e) => return fail("bad-request", e.to_string()),
                }
            } else {
                Array::f32(vec![1, 0], &[])
            };
            let batch = state.shape.first().copied().unwrap_or(1);
            if batch == 0 {
                return fail("shape", "batch 0".into());
            }
            if batch > c.max_batch {
                return fail(
                    "too-large",
                    format!("batch {batch} is over {}", c.max_batch),
                );
            }
            for cam in &c.cameras {
                let images = codec::get(&map, "images");
                match images.map(|i| codec::get_array(i, &cam.name)) {
                    Some(Ok(a))
                        if a.dtype == Dtype::U8
                            && a.shape == [batch, cam.height as usize, cam.width as usize, 3] => {}
                    Some(Ok(a)) => {
                        return fail(
                            "shape",
                            format!("images.{} is {} {:?}", cam.name, a.dtype.name(), a.shape),
                        );
                    }
                    Some(Err(e)) => return fail("bad-request", e.to_string()),
                    None => return fail("bad-request", "`images` is missing".into()),
                }
            }
            let prompts: Vec<String> = match codec::get(&map, "prompt") {
                Some(Value::Array(p)) if p.len() == batch => p
                    .iter()
                    .map(|s| s.as_str().unwrap_or("").to_string())
                    .collect(),
                _ => return fail("bad-request", format!("`prompt` must be {batch} strings")),
            };
            let values = state.to_f32().unwrap_or_default();
            let mut data = vec![0.0f32; batch * n];
            let copied = if c.holds_still() {
                0
            } else {
                c.action_dim.min(c.state_dim)
            };
            for b in 0..batch {
                for t in 0..c.chunk {
                    for k in 0..copied {
                        data[b * n + t * c.padded_dim + k] = values[b * c.state_dim + k];
                    }
                }
            }
            let id = *next_id;
            *next_id += 1;
            prefixes.push((id, batch, data));
            if prefixes.len() > c.max_prefixes {
                prefixes.remove(0);
            }
            let mut s = stats(shared);
            s.prefixes += 1;
            s.prompts.extend(prompts);
            drop(s);
            reply(codec::message(vec![
                ("type", Value::from("prefix")),
                ("seq", Value::from(seq)),
                ("prefix", Value::from(id)),
                ("batch", Value::from(batch as u64)),
                model_ms(),
            ]))
        }
        "velocity" | "sample" => {
            let Ok(id) = codec::get_u64(&map, "prefix") else {
                return fail("bad-request", "`prefix` is missing".into());
            };
            let Some((_, batch, data)) = prefixes.iter().find(|p| p.0 == id) else {
                return fail("unknown-prefix", format!("no prefix {id}"));
            };
            let (batch, data) = (*batch, data.clone());
            let key = if kind == "velocity" { "x" } else { "noise" };
            let x = match codec::get_array(&map, key) {
                Ok(a) if a.dtype == Dtype::F32 && a.shape == [batch, c.chunk, c.padded_dim] => {
                    a.to_f32().unwrap_or_default()
                }
                Ok(a) => {
                    return fail(
                        "shape",
                        format!(
                            "`{key}` is {} {:?}, expected <f4 [{batch}, {}, {}]",
                            a.dtype.name(),
                            a.shape,
                            c.chunk,
                            c.padded_dim
                        ),
                    );
                }
                Err(e) => return fail("bad-request", e.to_string()),
            };
            if kind == "sample" {
                stats(shared).samples += 1;
                let mut x = x;
                for k in 0..c.steps {
                    let (t, dt) = c.time.step(k, c.steps);
                    for (xi, di) in x.iter_mut().zip(&data) {
                        *xi += dt * field(c.time, *xi, *di, t);
                    }
                }
                return reply(codec::message(vec![
                    ("type", Value::from("chunk")),
                    ("seq", Value::from(seq)),
                    (
                        "actions",
                        Array::f32(vec![batch, c.chunk, c.padded_dim], &x).to_value(),
                    ),
                    model_ms(),
                ]));
            }
            let t = match codec::get_array(&map, "t") {
                Ok(a) if a.dtype == Dtype::F32 && a.shape == [batch] => {
                    a.to_f32().unwrap_or_default()
                }
                Ok(a) => return fail("shape", format!("`t` is {:?}, expected [{batch}]", a.shape)),
                Err(e) => return fail("bad-request", e.to_string()),
            };
            let count = {
                let mut s = stats(shared);
                s.velocities += 1;
                s.velocities
            };
            let mut v: Vec<f32> = x
                .iter()
                .zip(&data)
                .enumerate()
                .map(|(i, (xi, di))| field(c.time, *xi, *di, t[i / n]))
                .collect();
            let mut shape = vec![batch, c.chunk, c.padded_dim];
            let fault = c
                .fault
                .filter(|f| f.at == count && !shared.fault_fired.swap(true, Ordering::SeqCst));
            match fault.map(|f| f.kind) {
                Some(FaultKind::WrongShape) => {
                    shape[2] -= 1;
                    v.truncate(batch * c.chunk * (c.padded_dim - 1));
                }
                Some(FaultKind::NonFinite) => v[0] = f32::NAN,
                Some(FaultKind::Error) => {
                    return Answer::Fault(
                        FaultKind::Error,
                        error(
                            Some(seq),
                            "internal",
                            "the toy field fails on request".into(),
                        ),
                    );
                }
                Some(FaultKind::HostileText) => {
                    return Answer::Fault(
                        FaultKind::HostileText,
                        error(
                            Some(seq),
                            "internal",
                            "\u{1b}]0;owned\u{7}\n::error::forged".into(),
                        ),
                    );
                }
                _ => {}
            }
            let value = codec::message(vec![
                ("type", Value::from("velocity")),
                ("seq", Value::from(seq)),
                ("v", Array::f32(shape, &v).to_value()),
                model_ms(),
            ]);
            match fault {
                Some(f) => Answer::Fault(f.kind, value),
                None => reply(value),
            }
        }
        "release" => {
            if let Ok(id) = codec::get_u64(&map, "prefix") {
                prefixes.retain(|p| p.0 != id);
            }
            stats(shared).releases += 1;
            reply(codec::message(vec![
                ("type", Value::from("released")),
                ("seq", Value::from(seq)),
            ]))
        }
        other => fail("bad-request", format!("unknown type {other:?}")),
    }
}

/// The exact field to the data point `d`.
fn field(time: TimeConvention, x: f32, d: f32, t: f32) -> f32 {
    match time {
        TimeConvention::NoiseAtOne => (x - d) / t.max(1e-6),
        TimeConvention::NoiseAtZero => (d - x) / (1.0 - t).max(1e-6),
    }
}
