//! Load on `hymes serve`: requests per second and latency percentiles for 1, 8 and 64 concurrent
//! sessions, against what one request costs without the server (the same program and policy
//! called in process), so the table says what serving adds.
//!
//!     cargo run --release -p hymes-serve --example load [-- --policy DIR --requests N]
//!
//! Defaults: the committed arena policy (SO-101 joint positions, language-conditioned) and the
//! lift program, 40 requests a session after 3 of warm-up, the server's default pool (one policy
//! session per core). Each client is a thread with a blocking websocket; a request is the
//! arena's observation shape (the policy's observation vector, the six-number state, the prompt).

use std::net::TcpStream;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use hymes_loop::record::Identity;
use hymes_loop::{ServedConfig, ServedEpisode};
use hymes_policy::{LocalPolicy, Manifest, MotorPolicy, Policy, PolicyObservation};
use hymes_remote::codec::{self, Array};
use hymes_runtime::types::{Observation, Proprio, Vec3};
use hymes_runtime::{Limits, Sandbox};
use hymes_serve::{ServeConfig, ServedProgram, Server, Space};
use rmpv::Value;
use tokio_tungstenite::tungstenite::{self, Message};

const PROMPT: &str = "press the button three times";

fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn request(vector_dim: usize, state: &[f64]) -> Vec<u8> {
    let vector: Vec<f32> = (0..vector_dim)
        .map(|i| (i as f32 * 0.37).sin() * 0.1)
        .collect();
    let s = Array {
        dtype: codec::Dtype::F64,
        shape: vec![state.len()],
        data: state.iter().flat_map(|v| v.to_le_bytes()).collect(),
    };
    codec::to_bytes(&codec::message(vec![
        (
            "observation/vector",
            Array::f32(vec![vector_dim], &vector).to_value(),
        ),
        ("observation/state", s.to_value()),
        ("prompt", Value::from(PROMPT)),
    ]))
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn main() {
    let policy_dir = arg("--policy")
        .map(PathBuf::from)
        .unwrap_or_else(hymes_policy::arena_policy_dir);
    let requests: usize = arg("--requests").and_then(|n| n.parse().ok()).unwrap_or(40);
    let manifest = Manifest::load(&policy_dir).expect("the policy's manifest");
    let space = Space::of(&LocalPolicy::spec_of(&manifest)).expect("a space hymes serve adapts");
    let vector_dim = manifest.observation.dim;
    let state: Vec<f64> = match space {
        Space::So101Joints => {
            let mut s = hymes_so101::HOME_RAD.to_vec();
            s.push(0.5);
            s
        }
        Space::EeDelta { .. } => vec![-0.05, 0.02, 1.17, 3.1, 0.0, 0.1, 0.039, -0.039],
    };
    let bytes = hymes_tests::fixtures().bytes("lift");
    let sandbox = Sandbox::new(Limits::default()).expect("sandbox");
    let program = sandbox.load(&bytes).expect("lift loads");

    // What one request costs without the server: the same episode step in process.
    let mut policy = LocalPolicy::new(Policy::load(&policy_dir).expect("policy"));
    let spec = policy.spec().clone();
    let proprio = Proprio {
        joints_rad: state[..5.min(state.len())].to_vec(),
        ee_position: Vec3 {
            x: 0.2,
            y: 0.0,
            z: 0.1,
        },
        gripper: 0.5,
    };
    let observation = Observation {
        step: 0,
        time_s: 0.0,
        proprio,
        keypoints: Vec::new(),
        cue: None,
    };
    let served = ServedConfig {
        rows: 5,
        ..ServedConfig::default()
    };
    let mut direct = Vec::new();
    let hold = state.clone();
    let adapter = hymes_policy::so101_adapter();
    let envelope = space.envelope();
    let vector: Vec<f32> = (0..vector_dim)
        .map(|i| (i as f32 * 0.37).sin() * 0.1)
        .collect();
    // The state never moves (nothing executes the rows), so the lift never finishes: every
    // request samples a steered chunk, here and through the server.
    let mut episode = ServedEpisode::start(
        Some(program.instance()),
        PROMPT,
        observation.clone(),
        &spec,
        7,
        served.clone(),
    )
    .expect("init");
    for _ in 0..(requests + 3) {
        let shown = PolicyObservation {
            vector: &vector,
            state: &state,
            frames: &[],
            instruction: PROMPT,
        };
        let t = Instant::now();
        let _ = episode
            .step(
                observation.clone(),
                shown,
                &mut policy,
                &adapter,
                &envelope,
                &hold,
            )
            .expect("a step");
        direct.push(t.elapsed().as_secs_f64() * 1e3);
    }
    direct.drain(..3);
    direct.sort_by(f64::total_cmp);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "policy {} ({}), program lift, {requests} requests a session, {cores} cores",
        manifest.name,
        space.name()
    );
    println!();
    println!("| sessions | requests/s | p50 ms | p90 ms | p99 ms |");
    println!("|---|---|---|---|---|");
    println!(
        "| in process, no server (1) | {:.0} | {:.2} | {:.2} | {:.2} |",
        1e3 / (direct.iter().sum::<f64>() / direct.len() as f64),
        percentile(&direct, 0.5),
        percentile(&direct, 0.9),
        percentile(&direct, 0.99)
    );

    let identity = |name: &str| Identity {
        name: name.into(),
        digest: "0".repeat(64),
    };
    let mut config = ServeConfig::new(
        hymes_policy::PolicySource::Folder(policy_dir.clone()),
        identity(&manifest.name),
        Some(ServedProgram {
            program,
            identity: identity("lift.wasm"),
        }),
    );
    config.addr = "127.0.0.1:0".parse().expect("addr");
    config.max_sessions = 128;
    let server = Server::start(config).expect("server");
    let addr = server.addr();
    for sessions in [1usize, 8, 64] {
        let started = Instant::now();
        let latencies: Vec<Vec<f64>> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..sessions)
                .map(|i| {
                    let state = state.clone();
                    scope.spawn(move || {
                        let stream = TcpStream::connect(addr).expect("tcp");
                        stream.set_nodelay(true).expect("nodelay");
                        stream
                            .set_read_timeout(Some(Duration::from_secs(120)))
                            .expect("timeout");
                        let (mut ws, _) = tungstenite::client(format!("ws://{addr}/"), stream)
                            .expect("handshake");
                        ws.read().expect("metadata");
                        let mut out = Vec::with_capacity(requests);
                        for k in 0..(requests + 3) {
                            let body = request(vector_dim, &state);
                            let t = Instant::now();
                            ws.send(Message::binary(body)).expect("send");
                            match ws.read().expect("reply") {
                                Message::Binary(_) => {}
                                other => panic!("session {i}: {other:?}"),
                            }
                            if k >= 3 {
                                out.push(t.elapsed().as_secs_f64() * 1e3);
                            }
                        }
                        out
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("client"))
                .collect()
        });
        let wall = started.elapsed().as_secs_f64();
        let mut all: Vec<f64> = latencies.into_iter().flatten().collect();
        all.sort_by(f64::total_cmp);
        let total = sessions * (requests + 3);
        println!(
            "| {sessions} | {:.0} | {:.2} | {:.2} | {:.2} |",
            total as f64 / wall,
            percentile(&all, 0.5),
            percentile(&all, 0.9),
            percentile(&all, 0.99)
        );
    }
}
