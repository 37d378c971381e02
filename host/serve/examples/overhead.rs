//! What `hymes serve` adds to a request beyond the model's own time: one session sends LIBERO-
//! shaped requests (or an SO-101's, by the policy's action space) one after another, and each
//! request's wall time at the client is set against the model's time inside it.
//!
//!     cargo run --release -p hymes-serve --example overhead -- --policy host/serve/assets/libero-hold
//!     scripts/serve-vla --model smolvla --full --libero --port 8765 &   # full-size SmolVLA, random weights
//!     cargo run --release -p hymes-serve --example overhead -- --policy ws://127.0.0.1:8765 --requests 20
//!
//! Options: `--policy` (a folder or `ws://HOST:PORT`; the committed `libero-hold` by default),
//! `--requests N` (measured, after 2 of warm-up; 50 by default), `--baseline` (no program: the
//! policy unsteered), `--timeout-s S` (a velocity server's reply timeout, 120 by default). The lift program steers; the state sent never moves, so its stage never
//! verifies and every request samples a steered chunk: the policy's prefix (one `condition`)
//! and one velocity call per Euler step.
//!
//! The model's time: for a local ONNX policy the time spent inside its calls (ONNX Runtime); for
//! a velocity server the model's own time the server reports (`model_ms`, VELOCITY_PROTOCOL.md),
//! beside the calls' round trips as hymes timed them (model + transport). What serve adds is
//! the request's wall time at the client less the model's: the client's websocket and msgpack,
//! reading the request, the program (select, verify, update), grounding, eq. 9, the guidance
//! gradient at every Euler step, the envelope and the reply, plus the velocity protocol's
//! transport for a remote policy.

use std::net::TcpStream;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use hymes_loop::record::Identity;
use hymes_policy::{
    FieldError, MotorPolicy, PolicyObservation, PolicySource, PolicySpec, VelocityField,
};
use hymes_remote::codec::{self, Array};
use hymes_runtime::{Limits, Sandbox};
use hymes_serve::{ServeConfig, ServedProgram, Server, Space};
use rmpv::Value;
use tokio_tungstenite::tungstenite::{self, Message};

fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

/// A policy whose calls are timed into a shared total.
struct Timed {
    inner: Box<dyn MotorPolicy>,
    spent: Arc<Mutex<Duration>>,
}

impl Timed {
    fn time<R>(&mut self, f: impl FnOnce(&mut dyn MotorPolicy) -> R) -> R {
        let t = Instant::now();
        let out = f(&mut *self.inner);
        *self.spent.lock().unwrap_or_else(PoisonError::into_inner) += t.elapsed();
        out
    }
}

impl VelocityField for Timed {
    fn horizon(&self) -> usize {
        self.inner.horizon()
    }
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }
    fn context_dim(&self) -> usize {
        self.inner.context_dim()
    }
    fn velocity(
        &mut self,
        x: &[f32],
        time: &[f32],
        context: &[f32],
        out: &mut [f32],
    ) -> Result<(), FieldError> {
        self.time(|p| p.velocity(x, time, context, out))
    }
}

impl MotorPolicy for Timed {
    fn spec(&self) -> &PolicySpec {
        self.inner.spec()
    }
    fn condition(&mut self, rows: &[PolicyObservation<'_>]) -> Result<Vec<f32>, FieldError> {
        self.time(|p| p.condition(rows))
    }
    fn max_batch(&self) -> Option<usize> {
        self.inner.max_batch()
    }
}

fn ndarray_f64(values: &[f64]) -> Value {
    Array {
        dtype: codec::Dtype::F64,
        shape: vec![values.len()],
        data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
    .to_value()
}

/// A request for a policy of `spec` in `space`: LIBERO's (two 224x224 images, the 8-number
/// state) or an SO-101's (the observation vector when the policy reads one, the six joints).
fn request(spec: &PolicySpec, space: &Space) -> Vec<u8> {
    let image = Array::u8(vec![224, 224, 3], vec![96; 224 * 224 * 3]).to_value();
    let mut pairs = vec![
        ("observation/image", image.clone()),
        ("observation/wrist_image", image),
    ];
    match space {
        Space::EeDelta { .. } => pairs.push((
            "observation/state",
            ndarray_f64(&[-0.05, 0.02, 1.17, 3.1, 0.0, 0.1, 0.039, -0.039]),
        )),
        Space::So101Joints => {
            let mut state = hymes_so101::HOME_RAD.to_vec();
            state.push(0.5);
            pairs.push(("observation/state", ndarray_f64(&state)));
            if let Some(dim) = spec.needs.vector.filter(|d| *d != 6) {
                let v: Vec<f32> = (0..dim).map(|i| (i as f32 * 0.37).sin() * 0.1).collect();
                pairs.push(("observation/vector", Array::f32(vec![dim], &v).to_value()));
            }
        }
    }
    pairs.push(("prompt", Value::from("lift the bowl")));
    codec::to_bytes(&codec::message(pairs))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn main() {
    let policy = arg("--policy").unwrap_or_else(|| {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets/libero-hold")
            .display()
            .to_string()
    });
    let requests: usize = arg("--requests").and_then(|n| n.parse().ok()).unwrap_or(50);
    let baseline = std::env::args().any(|a| a == "--baseline");
    let source = PolicySource::parse(&policy);
    let remote = matches!(source, PolicySource::Url(_))
        || hymes_policy::motor::RemoteManifest::load(std::path::Path::new(&policy))
            .ok()
            .flatten()
            .is_some();
    let spec = hymes_remote::policy_spec(&source).expect("the policy's spec");
    let space = Space::of(&spec).expect("a space hymes serve adapts");

    let identity = |name: &str| Identity {
        name: name.into(),
        digest: "0".repeat(64),
    };
    let program = (!baseline).then(|| ServedProgram {
        program: Sandbox::new(Limits::default())
            .expect("sandbox")
            .load(&hymes_tests::fixtures().bytes("lift"))
            .expect("the lift program loads"),
        identity: identity("lift.wasm"),
    });
    let spent = Arc::new(Mutex::new(Duration::ZERO));
    let mut config = ServeConfig::new(source.clone(), identity(&policy), program);
    let opened = Arc::clone(&spent);
    let timeout = Duration::from_secs_f64(
        arg("--timeout-s")
            .and_then(|t| t.parse().ok())
            .unwrap_or(120.0),
    );
    config.open_policy = Box::new(move || {
        // A full-size VLA on a CPU answers a prefix in seconds: a server's address is opened with
        // `--timeout-s` (120 by default), not the client's 10 s.
        let inner: Box<dyn MotorPolicy> = match &source {
            PolicySource::Url(url) => Box::new(
                hymes_remote::RemotePolicy::open(
                    url,
                    hymes_remote::Timeouts {
                        connect: Duration::from_secs(10),
                        request: timeout,
                    },
                )
                .map_err(|e| e.to_string())?,
            ),
            other => hymes_remote::open_policy(other).map_err(|e| e.to_string())?,
        };
        Ok(Box::new(Timed {
            inner,
            spent: Arc::clone(&opened),
        }) as Box<dyn MotorPolicy>)
    });
    config.addr = "127.0.0.1:0".parse().expect("addr");
    config.policies = 1;
    let server = Server::start(config).expect("the server starts");

    let stream = TcpStream::connect(server.addr()).expect("tcp");
    stream
        .set_read_timeout(Some(Duration::from_secs(600)))
        .expect("timeout");
    stream.set_nodelay(true).expect("nodelay");
    let (mut ws, _) =
        tungstenite::client(format!("ws://{}/", server.addr()), stream).expect("handshake");
    ws.read().expect("metadata");
    let bytes = request(&spec, &space);
    let mut wall = Vec::new();
    let mut calls = Vec::new();
    let mut model = Vec::new();
    let spent_now = || *spent.lock().unwrap_or_else(PoisonError::into_inner);
    for i in 0..requests + 2 {
        let (calls0, model0) = (spent_now(), hymes_remote::totals::totals().model);
        let t = Instant::now();
        ws.send(Message::binary(bytes.clone())).expect("send");
        match ws.read().expect("a reply") {
            Message::Binary(_) => {}
            other => panic!("expected a reply, got {other:?}"),
        }
        let w = t.elapsed().as_secs_f64() * 1e3;
        let c = (spent_now() - calls0).as_secs_f64() * 1e3;
        let m = (hymes_remote::totals::totals().model - model0).as_secs_f64() * 1e3;
        if i >= 2 {
            wall.push(w);
            calls.push(c);
            model.push(if remote { m } else { c });
        }
    }
    let n = wall.len() as f64;
    let (sum_wall, sum_calls, sum_model) = (
        wall.iter().sum::<f64>(),
        calls.iter().sum::<f64>(),
        model.iter().sum::<f64>(),
    );
    let added: Vec<f64> = wall.iter().zip(&model).map(|(w, m)| w - m).collect();
    println!(
        "policy {policy} ({}, {} steps a chunk), {}, {requests} requests, one session",
        if remote {
            "velocity server"
        } else {
            "local ONNX"
        },
        spec.steps,
        if baseline {
            "baseline (unsteered)"
        } else {
            "steered by lift"
        }
    );
    println!(
        "per request, mean (median): wall at the client {:.2} ms ({:.2}); policy calls {:.2} ms ({:.2}); the model's own {:.2} ms ({:.2})",
        sum_wall / n,
        median(wall.clone()),
        sum_calls / n,
        median(calls.clone()),
        sum_model / n,
        median(model.clone()),
    );
    println!(
        "serve adds {:.3} ms a request, mean (median {:.3}): {:.2} % of the model's time{}",
        added.iter().sum::<f64>() / n,
        median(added.clone()),
        100.0 * (sum_wall - sum_model) / sum_model,
        if remote {
            format!(
                "; of it the velocity protocol's transport (round trips less the model) {:.3} ms",
                (sum_calls - sum_model) / n
            )
        } else {
            String::new()
        }
    );
}
