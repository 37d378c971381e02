//! `hymes serve --policy ws://...`: a velocity server (hymes-remote's toy server in LIBERO's
//! shapes, standing in for LeRobot's VLAs behind python/hymes-vla) served to openpi clients: the
//! metadata, the program steering the remote field per Euler step (lambda > 0, the end effector
//! rising toward the program's target through a stand-in for LIBERO's controller), baseline
//! serving (the model's own unguided chunk, nothing steering), the server's EE-delta convention
//! (refused when missing), and the server failing mid-episode: the episode ends with a
//! `hymes: policy-server:` text frame, serve stays up and serves the next episode once the server
//! is back. The same against LeRobot's tiny SmolVLA and openpi's LIBERO client:
//! tests/openpi_clients.rs.

use std::net::TcpStream;
use std::sync::mpsc;
use std::time::Duration;

use hymes_loop::record::Identity;
use hymes_policy::{MotorPolicy, PolicyObservation, PolicySource};
use hymes_remote::codec::{self, Array};
use hymes_remote::toy::{Fault, FaultKind, ToyConfig, ToyServer};
use hymes_remote::{RemotePolicy, Timeouts};
use hymes_runtime::{Limits, Sandbox};
use hymes_serve::{POLICY_SERVER, ServeConfig, ServeError, ServeEvent, ServedProgram, Server};
use rmpv::Value;
use tokio_tungstenite::tungstenite::{self, Message, WebSocket};

type Socket = WebSocket<TcpStream>;

fn identity(name: &str) -> Identity {
    Identity {
        name: name.into(),
        digest: "0".repeat(64),
    }
}

/// `hymes serve --policy <url>` with the lift program (or none: `--baseline`), one policy
/// session, on a free port.
fn serve(url: &str, steered: bool) -> Result<(Server, mpsc::Receiver<ServeEvent>), ServeError> {
    serve_with(url, steered, |_| {})
}

/// The same, `configure`d.
fn serve_with(
    url: &str,
    steered: bool,
    configure: impl FnOnce(&mut ServeConfig),
) -> Result<(Server, mpsc::Receiver<ServeEvent>), ServeError> {
    let program = steered.then(|| ServedProgram {
        program: Sandbox::new(Limits::default())
            .expect("sandbox")
            .load(&hymes_tests::fixtures().bytes("lift"))
            .expect("the lift program loads"),
        identity: identity("lift.wasm"),
    });
    let mut config = ServeConfig::new(PolicySource::parse(url), identity("toy"), program);
    config.addr = "127.0.0.1:0".parse().expect("addr");
    config.policies = 1;
    let (tx, rx) = mpsc::channel();
    config.events = Some(tx);
    configure(&mut config);
    Server::start(config).map(|s| (s, rx))
}

fn connect(server: &Server) -> Socket {
    let stream = TcpStream::connect(server.addr()).expect("tcp");
    stream
        .set_read_timeout(Some(Duration::from_secs(30)))
        .expect("timeout");
    let (mut ws, _) =
        tungstenite::client(format!("ws://{}/", server.addr()), stream).expect("handshake");
    match ws.read().expect("metadata frame") {
        Message::Binary(_) => ws,
        other => panic!("expected binary metadata, got {other:?}"),
    }
}

fn metadata(server: &Server) -> Value {
    let stream = TcpStream::connect(server.addr()).expect("tcp");
    let (mut ws, _) =
        tungstenite::client(format!("ws://{}/", server.addr()), stream).expect("handshake");
    match ws.read().expect("metadata frame") {
        Message::Binary(b) => codec::from_bytes(&b).expect("msgpack map"),
        other => panic!("expected binary metadata, got {other:?}"),
    }
}

const START: [f64; 8] = [-0.05, 0.02, 1.17, 3.1, 0.0, 0.1, 0.039, -0.039];
/// LIBERO's OSC moved the end effector 5.3 cm in 5 steps of action 1 (libero.md).
const METRES_PER_UNIT_ROW: f64 = 0.0106;
const PROMPT: &str = "lift the bowl";

/// What openpi's LIBERO client sends: two uint8 224x224 images, the float64 state, the prompt.
fn libero_request(state: &[f64; 8]) -> Vec<u8> {
    let image = Array::u8(vec![224, 224, 3], vec![128; 224 * 224 * 3]).to_value();
    let state = Array {
        dtype: codec::Dtype::F64,
        shape: vec![8],
        data: state.iter().flat_map(|v| v.to_le_bytes()).collect(),
    };
    codec::to_bytes(&codec::message(vec![
        ("observation/image", image.clone()),
        ("observation/wrist_image", image),
        ("observation/state", state.to_value()),
        ("prompt", Value::from(PROMPT)),
    ]))
}

/// A reply's map, or the text of a text frame.
fn ask(ws: &mut Socket, state: &[f64; 8]) -> Result<Value, String> {
    ws.send(Message::binary(libero_request(state)))
        .expect("send");
    loop {
        match ws.read() {
            Ok(Message::Binary(b)) => return Ok(codec::from_bytes(&b).expect("a reply map")),
            Ok(Message::Text(t)) => return Err(t.to_string()),
            Ok(Message::Ping(_) | Message::Pong(_)) => continue,
            Ok(other) => return Err(format!("unexpected {other:?}")),
            Err(e) => return Err(format!("read failed: {e}")),
        }
    }
}

fn rows(reply: &Value) -> Vec<f32> {
    let a = codec::get_array(reply, "actions").expect("actions ndarray");
    assert_eq!(a.shape, vec![5, 7], "five LIBERO rows");
    a.to_f32().expect("f32")
}

fn hymes_field<'v>(reply: &'v Value, key: &str) -> &'v Value {
    codec::get(codec::get(reply, "hymes").expect("hymes map"), key).expect(key)
}

/// Executes the rows through the stand-in for LIBERO's controller.
fn execute(state: &mut [f64; 8], rows: &[f32]) {
    for row in rows.chunks(7) {
        for k in 0..3 {
            state[k] += METRES_PER_UNIT_ROW * f64::from(row[k]);
        }
    }
}

/// LIBERO's shapes with one camera the server reads at 64x64 (serve resizes the client's
/// 224x224 frames to it).
fn libero_toy() -> ToyConfig {
    ToyConfig {
        cameras: vec![hymes_policy::CameraNeed {
            name: "observation.images.image".into(),
            width: 64,
            height: 64,
        }],
        ..ToyConfig::libero()
    }
}

#[test]
fn the_metadata_says_the_remote_policys_space_and_mode() {
    let toy = ToyServer::start(libero_toy()).expect("toy server");
    let (server, _) = serve(&toy.url, true).expect("serves the toy");
    let m = metadata(&server);
    assert_eq!(codec::get_str(&m, "action_space"), Ok("ee-delta"));
    assert_eq!(codec::get_u64(&m, "action_dim"), Ok(7));
    assert_eq!(codec::get_u64(&m, "state_dim"), Ok(8));
    assert_eq!(codec::get_u64(&m, "horizon"), Ok(10));
    assert_eq!(codec::get_u64(&m, "chunk"), Ok(5));
    assert_eq!(codec::get_str(&m, "mode"), Ok("hymes"));
    let program = codec::get(&m, "program").expect("program");
    assert_eq!(codec::get_str(program, "name"), Ok("lift.wasm"));
    drop(server);
    let (baseline, _) = serve(&toy.url, false).expect("serves the toy unsteered");
    let m = metadata(&baseline);
    assert_eq!(codec::get_str(&m, "mode"), Ok("baseline"));
    assert_eq!(codec::get(&m, "program"), Some(&Value::Nil));
}

/// The lift program steers the toy field (whose own chunk holds the arm still) one velocity call
/// per Euler step: lambda > 0 and the end effector rises toward +10 cm; served as the baseline the
/// same field sends the model's own chunk, lambda none, and the arm stays.
#[test]
fn a_program_steers_the_remote_field_per_euler_step_and_the_baseline_does_not() {
    let toy = ToyServer::start(libero_toy()).expect("toy server");
    let (server, events) = serve(&toy.url, true).expect("serves the toy");
    let mut ws = connect(&server);
    let mut state = START;
    let requests = 12;
    for request in 1..=requests {
        let reply = ask(&mut ws, &state).expect("a reply");
        let rows = rows(&reply);
        assert!(rows.iter().all(|v| v.is_finite() && v.abs() <= 1.0));
        assert_eq!(hymes_field(&reply, "mode").as_str(), Some("hymes"));
        if request == 1 {
            let lambda = hymes_field(&reply, "lambda").as_f64();
            assert!(
                lambda.is_some_and(|l| l > 0.0),
                "the first chunk is steered: lambda {lambda:?}"
            );
        }
        execute(&mut state, &rows);
    }
    let rose = state[2] - START[2];
    eprintln!(
        "steered through the toy field: the end effector rose {rose:.3} m in {requests} requests"
    );
    assert!(
        rose > 0.05,
        "steered through the remote field the end effector rose {rose:.3} m toward +0.10 m"
    );
    let stats = toy.stats();
    let seen: Vec<ServeEvent> = events.try_iter().collect();
    let steered = seen
        .iter()
        .filter(|ServeEvent::Request { steered, .. }| *steered)
        .count();
    assert!(steered >= 1, "some chunks were steered");
    // One prefix and one velocity call per Euler step (10) for every request whose chunk was
    // sampled (a request after the plan is done holds the arm without the policy).
    let sampled = seen
        .iter()
        .filter(|ServeEvent::Request { plan_done, .. }| !*plan_done)
        .count();
    assert!(sampled >= 1);
    assert_eq!(
        (stats.prefixes, stats.velocities),
        (sampled, 10 * sampled),
        "{stats:?}"
    );
    drop(ws);
    drop(server);

    // The baseline: no program, the model's own chunk.
    let (baseline, events) = serve(&toy.url, false).expect("serves the toy unsteered");
    let mut ws = connect(&baseline);
    let mut state = START;
    let mut sent = Vec::new();
    for _ in 0..4 {
        let reply = ask(&mut ws, &state).expect("a reply");
        assert_eq!(hymes_field(&reply, "lambda"), &Value::Nil, "nothing steers");
        assert_eq!(hymes_field(&reply, "mode").as_str(), Some("baseline"));
        let r = rows(&reply);
        execute(&mut state, &r);
        sent.push(r);
    }
    assert!(
        events.try_iter().all(
            |ServeEvent::Request {
                 steered,
                 baseline,
                 lambda,
                 ..
             }| !steered && baseline && lambda.is_none()
        ),
        "every baseline request unsteered"
    );
    // The model's own unguided chunk for the same observation: the toy's `sample`.
    let mut policy = RemotePolicy::open(&toy.url, Timeouts::default()).expect("opens the toy");
    let spec = policy.spec().clone();
    let frame = hymes_policy::RgbFrame {
        width: 64,
        height: 64,
        rgb: vec![128; 64 * 64 * 3],
    };
    policy
        .condition(&[PolicyObservation {
            vector: &[],
            state: &START,
            frames: std::slice::from_ref(&frame),
            instruction: PROMPT,
        }])
        .expect("a prefix");
    let noise = vec![0.7f32; spec.horizon * spec.field_dim];
    let own = policy
        .reference_sample(&noise)
        .expect("the toy samples")
        .expect("a chunk");
    let own_rows: Vec<f32> = own
        .chunks(spec.field_dim)
        .take(5)
        .flat_map(|row| row[..7].to_vec())
        .collect();
    for (i, r) in sent.iter().enumerate() {
        let off = r
            .iter()
            .zip(&own_rows)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(
            off < 1e-4,
            "baseline request {}: the served rows are the model's own chunk within {off}",
            i + 1
        );
    }
    let moved = (state[2] - START[2]).abs();
    assert!(moved < 1e-3, "the baseline moved the arm {moved:.4} m");
}

/// The server answers an `error` mid-episode: that episode ends with the typed text frame, the
/// session stays open and its next request is a new episode; a second session is served too.
#[test]
fn a_policy_server_error_ends_the_episode_and_the_next_request_is_served() {
    let toy = ToyServer::start(ToyConfig {
        // The second request's fifth Euler step.
        fault: Some(Fault {
            at: 15,
            kind: FaultKind::Error,
        }),
        ..libero_toy()
    })
    .expect("toy server");
    let (server, _) = serve(&toy.url, true).expect("serves the toy");
    let mut ws = connect(&server);
    let first = ask(&mut ws, &START).expect("the first request is served");
    assert_eq!(hymes_field(&first, "episode").as_u64(), Some(1));
    let ended = ask(&mut ws, &START).expect_err("the server failed");
    assert!(ended.starts_with(POLICY_SERVER), "{ended}");
    assert!(
        ended.contains("error internal"),
        "names the failure: {ended}"
    );
    assert!(ended.contains(&toy.url), "names the server: {ended}");
    assert!(
        ended.contains("the next request starts a new episode"),
        "says what to do: {ended}"
    );
    let next = ask(&mut ws, &START).expect("the same session goes on");
    assert_eq!(hymes_field(&next, "episode").as_u64(), Some(2));
    assert_eq!(hymes_field(&next, "request").as_u64(), Some(1));
    let mut other = connect(&server);
    ask(&mut other, &START).expect("another session is served");
}

/// The server killed mid-episode: the episode ends with the text frame; while the server is down
/// every request gets the same frame and nothing hangs; once it is back on its port, the session
/// and a new one are served.
#[test]
fn a_killed_policy_server_ends_the_episode_and_serve_recovers_once_it_is_back() {
    let toy = ToyServer::start(ToyConfig {
        fault: Some(Fault {
            at: 15,
            kind: FaultKind::Kill,
        }),
        ..libero_toy()
    })
    .expect("toy server");
    let addr: std::net::SocketAddr = toy.url.trim_start_matches("ws://").parse().expect("addr");
    let (server, _) = serve(&toy.url, true).expect("serves the toy");
    let mut ws = connect(&server);
    ask(&mut ws, &START).expect("the first request is served");
    let ended = ask(&mut ws, &START).expect_err("the server was killed");
    eprintln!("{ended}");
    assert!(ended.starts_with(POLICY_SERVER), "{ended}");
    assert!(ended.contains("closed"), "names the failure: {ended}");
    drop(toy);
    let down = ask(&mut ws, &START).expect_err("the server is down");
    assert!(down.starts_with(POLICY_SERVER), "{down}");
    assert!(down.contains("cannot connect"), "{down}");
    let back = ToyServer::start_at(libero_toy(), addr).expect("the server is back on its port");
    let reply = ask(&mut ws, &START).expect("served once the server is back");
    assert_eq!(hymes_field(&reply, "episode").as_u64(), Some(3));
    let mut other = connect(&server);
    ask(&mut other, &START).expect("a new session is served");
    assert!(back.stats().connections >= 1);
}

/// What a bare `ws://` cannot say must come from the server: an ee-delta server without its
/// convention is refused naming the missing field; so is one that reads another state.
#[test]
fn an_ee_delta_server_without_its_convention_is_refused_naming_the_field() {
    for (config, says) in [
        (
            ToyConfig {
                gripper: None,
                ..ToyConfig::libero()
            },
            "`gripper`",
        ),
        (
            ToyConfig {
                delta_scale_m: None,
                ..ToyConfig::libero()
            },
            "`delta_scale_m`",
        ),
        (
            ToyConfig {
                state_dim: 6,
                ..ToyConfig::libero()
            },
            "a state of 6 numbers, the ee-delta clients send 8",
        ),
    ] {
        let toy = ToyServer::start(config).expect("toy server");
        let e = serve(&toy.url, true).expect_err("refused");
        let text = e.to_string();
        assert!(text.contains(says), "{text}");
        assert!(text.contains(&toy.url), "names the policy: {text}");
    }
    let e = serve("ws://127.0.0.1:9", true).expect_err("nobody listens");
    assert!(
        e.to_string()
            .starts_with("cannot open the policy ws://127.0.0.1:9: cannot connect"),
        "{e}"
    );
}

/// A baseline session's trace says so: the run and its episode are `baseline`, no program.
#[test]
fn a_baseline_session_is_recorded_as_the_baseline() {
    use hymes_loop::record::Mode;
    let toy = ToyServer::start(libero_toy()).expect("toy server");
    let dir = std::env::temp_dir().join(format!("hymes-serve-baseline-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (server, _) =
        serve_with(&toy.url, false, |c| c.record = Some(dir.clone())).expect("serves the toy");
    let mut ws = connect(&server);
    for _ in 0..3 {
        ask(&mut ws, &START).expect("served");
    }
    ws.close(None).expect("close");
    let _ = ws.read();
    let path = dir.join("session-1.mcap");
    let trace = (0..100)
        .find_map(|_| {
            std::thread::sleep(Duration::from_millis(50));
            hymes_loop::TraceReader::open(&path).ok()
        })
        .expect("the session's trace reads back");
    assert_eq!(trace.run.mode, Mode::Baseline);
    assert_eq!(trace.run.program, None);
    assert_eq!(trace.episodes.len(), 1);
    assert_eq!(trace.episodes[0].meta.mode, Mode::Baseline);
    assert_eq!(trace.episodes[0].steps.len(), 2, "3 requests close 2 steps");
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}
