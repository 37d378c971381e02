//! `hymes serve` end to end over real sockets, with a websocket client of our own: the metadata,
//! a LIBERO-shaped request, a closed loop through a stand-in for LIBERO's controller (the end
//! effector moves 1.06 cm per action unit and row, as measured in LIBERO), episodes, the bounds,
//! every malformed request, health and the api key. The same server against openpi's own client
//! and real LIBERO: tests/openpi_clients.rs.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::mpsc;
use std::time::Duration;

use hymes_loop::record::Identity;
use hymes_policy::PolicySource;
use hymes_remote::codec::{self, Array};
use hymes_runtime::{Limits, Sandbox};
use hymes_serve::{ServeConfig, ServeEvent, ServedProgram, Server};
use rmpv::Value;
use tokio_tungstenite::tungstenite::{self, Message, WebSocket};

type Socket = WebSocket<TcpStream>;

fn policy_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/libero-hold")
}

/// A server with the libero-hold policy and the lift program, `configure`d, on a free port.
fn start(configure: impl FnOnce(&mut ServeConfig)) -> (Server, mpsc::Receiver<ServeEvent>) {
    start_with("lift", configure)
}

/// The same with the program fixture `program` (a bundled program or a hostile one).
fn start_with(
    fixture: &str,
    configure: impl FnOnce(&mut ServeConfig),
) -> (Server, mpsc::Receiver<ServeEvent>) {
    let bytes = hymes_tests::fixtures().bytes(fixture);
    let program = Sandbox::new(Limits::default())
        .expect("sandbox")
        .load(&bytes)
        .expect("the program loads");
    let identity = |name: &str| Identity {
        name: name.into(),
        digest: "0".repeat(64),
    };
    let mut config = ServeConfig::new(
        PolicySource::Folder(policy_dir()),
        identity("libero-hold"),
        Some(ServedProgram {
            program,
            identity: identity(&format!("{fixture}.wasm")),
        }),
    );
    config.addr = "127.0.0.1:0".parse().expect("addr");
    config.policies = 2;
    let (tx, rx) = mpsc::channel();
    config.events = Some(tx);
    configure(&mut config);
    (Server::start(config).expect("the server starts"), rx)
}

fn connect(server: &Server) -> Socket {
    connect_with(server, None).expect("connects")
}

fn connect_with(server: &Server, api_key: Option<&str>) -> Result<Socket, tungstenite::Error> {
    let stream = TcpStream::connect(server.addr()).expect("tcp");
    stream
        .set_read_timeout(Some(Duration::from_secs(30)))
        .expect("timeout");
    let mut request = tungstenite::client::IntoClientRequest::into_client_request(format!(
        "ws://{}/",
        server.addr()
    ))?;
    if let Some(key) = api_key {
        request.headers_mut().insert(
            "authorization",
            format!("Api-Key {key}").parse().expect("header"),
        );
    }
    tungstenite::client(request, stream)
        .map(|(ws, _)| ws)
        .map_err(|e| match e {
            tungstenite::HandshakeError::Failure(e) => e,
            tungstenite::HandshakeError::Interrupted(_) => {
                tungstenite::Error::Io(std::io::ErrorKind::WouldBlock.into())
            }
        })
}

/// The metadata frame every session starts with.
fn metadata(ws: &mut Socket) -> Value {
    match ws.read().expect("metadata frame") {
        Message::Binary(b) => codec::from_bytes(&b).expect("msgpack map"),
        other => panic!("expected binary metadata, got {other:?}"),
    }
}

/// What openpi's LIBERO client sends (libero.md): two uint8 224x224 images, the 8-number
/// float64 state, the prompt.
fn libero_request(state: &[f64; 8], prompt: &str) -> Vec<u8> {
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
        ("prompt", Value::from(prompt)),
    ]))
}

/// A reply's map, or the text of a text frame.
fn ask(ws: &mut Socket, bytes: Vec<u8>) -> Result<Value, String> {
    ws.send(Message::binary(bytes)).expect("send");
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

fn actions(reply: &Value) -> (Vec<usize>, Vec<f32>) {
    let a = codec::get_array(reply, "actions").expect("actions ndarray");
    assert_eq!(a.dtype, codec::Dtype::F32, "actions are float32");
    let values = a.to_f32().expect("f32");
    (a.shape, values)
}

fn hymes_field<'v>(reply: &'v Value, key: &str) -> &'v Value {
    codec::get(codec::get(reply, "hymes").expect("hymes map"), key).expect(key)
}

fn counter(reply: &Value, name: &str) -> i64 {
    codec::get(hymes_field(reply, "counters"), name)
        .and_then(Value::as_i64)
        .unwrap_or_else(|| panic!("no counter {name}"))
}

const START: [f64; 8] = [-0.05, 0.02, 1.17, 3.1, 0.0, 0.1, 0.039, -0.039];
/// LIBERO's OSC moved the end effector 5.3 cm in 5 steps of action 1 (libero.md).
const METRES_PER_UNIT_ROW: f64 = 0.0106;

#[test]
fn metadata_names_the_policy_program_and_chunk() {
    let (server, _events) = start(|_| {});
    let mut ws = connect(&server);
    let m = metadata(&mut ws);
    assert_eq!(codec::get_str(&m, "server"), Ok("hymes"));
    assert_eq!(codec::get_str(&m, "action_space"), Ok("ee-delta"));
    assert_eq!(codec::get_u64(&m, "action_dim"), Ok(7));
    assert_eq!(codec::get_u64(&m, "chunk"), Ok(5));
    let policy = codec::get(&m, "policy").expect("policy");
    assert_eq!(codec::get_str(policy, "name"), Ok("libero-hold"));
    let program = codec::get(&m, "program").expect("program");
    assert_eq!(codec::get_str(program, "name"), Ok("lift.wasm"));
}

/// Closed loop through a stand-in for LIBERO's controller: the program's constraint lifts the
/// end effector 10 cm, the policy alone keeps still.
#[test]
fn the_program_lifts_the_end_effector_in_closed_loop() {
    let (server, events) = start(|_| {});
    let mut ws = connect(&server);
    metadata(&mut ws);
    let mut state = START;
    let mut heights = vec![state[2]];
    let mut done_at = None;
    for request in 1..=30u32 {
        let reply = ask(&mut ws, libero_request(&state, "lift the bowl")).expect("a reply");
        let (shape, rows) = actions(&reply);
        assert_eq!(shape, vec![5, 7]);
        assert!(rows.iter().all(|v| v.is_finite() && v.abs() <= 1.0));
        assert_eq!(
            hymes_field(&reply, "request").as_u64(),
            Some(u64::from(request))
        );
        // The program counts every update; once its plan is done nothing is updated.
        let updates = done_at.map_or(request, |d| d);
        assert_eq!(counter(&reply, "requests"), i64::from(updates));
        if done_at.is_none() && hymes_field(&reply, "plan_done").as_bool() == Some(true) {
            done_at = Some(request);
        }
        for row in rows.chunks(7) {
            for k in 0..3 {
                state[k] += METRES_PER_UNIT_ROW * f64::from(row[k]);
            }
        }
        heights.push(state[2]);
    }
    let target = START[2] + 0.10;
    let reached = heights.iter().copied().fold(f64::MIN, f64::max);
    assert!(
        reached >= target - 0.015,
        "the end effector rose to {reached:.3} m, the program's target is {target:.3} m: {heights:?}"
    );
    assert!(
        done_at.is_some(),
        "the lift stage never verified: {heights:?}"
    );
    eprintln!("heights (m): {heights:.3?}; plan done at request {done_at:?}");
    let seen: Vec<ServeEvent> = events.try_iter().collect();
    assert_eq!(seen.len(), 30);
    let ServeEvent::Request { schema, .. } = &seen[0];
    let keys: Vec<(&str, &str)> = schema
        .iter()
        .map(|(k, v)| (k.as_str(), v.as_str()))
        .collect();
    assert_eq!(
        keys,
        vec![
            ("observation/image", "|u1 [224, 224, 3]"),
            ("observation/wrist_image", "|u1 [224, 224, 3]"),
            ("observation/state", "<f8 [8]"),
            ("prompt", "str"),
        ]
    );
}

#[test]
fn without_steering_the_policy_keeps_the_arm_near_where_it_is() {
    // lambda0 = 0: eq. 9's schedule gives the constraint no weight, the policy samples alone.
    let (server, events) = start(|c| c.served.schedule.lambda0 = 0.0);
    let mut ws = connect(&server);
    metadata(&mut ws);
    let mut state = START;
    for _ in 0..20 {
        let reply = ask(&mut ws, libero_request(&state, "lift the bowl")).expect("a reply");
        let (_, rows) = actions(&reply);
        for row in rows.chunks(7) {
            for k in 0..3 {
                state[k] += METRES_PER_UNIT_ROW * f64::from(row[k]);
            }
        }
    }
    let rose = state[2] - START[2];
    assert!(
        rose.abs() < 0.05,
        "with lambda0 = 0 the policy alone moved the end effector {rose:.3} m up"
    );
    assert_eq!(events.try_iter().count(), 20);
}

#[test]
fn a_new_prompt_or_a_reset_starts_a_new_episode_with_fresh_memory() {
    let (server, _events) = start(|_| {});
    let mut ws = connect(&server);
    metadata(&mut ws);
    for n in 1..=3 {
        let reply = ask(&mut ws, libero_request(&START, "task one")).expect("reply");
        assert_eq!(counter(&reply, "requests"), n);
    }
    let reply = ask(&mut ws, libero_request(&START, "task two")).expect("reply");
    assert_eq!(counter(&reply, "requests"), 1, "a new prompt, a new memory");
    assert_eq!(hymes_field(&reply, "episode").as_u64(), Some(2));
    let mut map = codec::from_bytes(&libero_request(&START, "task two")).expect("map");
    if let Value::Map(pairs) = &mut map {
        pairs.push((Value::from("hymes/reset"), Value::from(true)));
    }
    let reply = ask(&mut ws, codec::to_bytes(&map)).expect("reply");
    assert_eq!(counter(&reply, "requests"), 1, "reset: a new memory");
    assert_eq!(hymes_field(&reply, "episode").as_u64(), Some(3));
}

#[test]
fn an_episode_budget_ends_the_episode_and_the_next_request_starts_another() {
    let (server, _events) = start(|c| c.episode_requests = Some(3));
    let mut ws = connect(&server);
    metadata(&mut ws);
    for _ in 0..3 {
        ask(&mut ws, libero_request(&START, "same task")).expect("served");
    }
    let ended = ask(&mut ws, libero_request(&START, "same task")).expect_err("budget");
    assert!(
        ended.starts_with("hymes: episode ended: 3 requests"),
        "{ended}"
    );
    let reply = ask(&mut ws, libero_request(&START, "same task")).expect("a new episode");
    assert_eq!(hymes_field(&reply, "episode").as_u64(), Some(2));
    assert_eq!(counter(&reply, "requests"), 1);
}

fn state_array(dtype: codec::Dtype, shape: Vec<usize>, data: Vec<u8>) -> Value {
    Array { dtype, shape, data }.to_value()
}

fn with_state(state: Value) -> Vec<u8> {
    codec::to_bytes(&codec::message(vec![
        ("observation/state", state),
        ("prompt", Value::from("lift")),
    ]))
}

/// Every malformed request: a text frame naming what is wrong, that session closed, the server
/// still serving a new one.
#[test]
fn malformed_requests_get_a_text_frame_naming_the_problem() {
    let (server, _events) = start(|_| {});
    let f64s = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let str_keyed = Value::Map(vec![
        (Value::from("__ndarray__"), Value::from(true)),
        (Value::from("data"), Value::Binary(f64s(&START))),
        (Value::from("dtype"), Value::from("<f8")),
        (Value::from("shape"), Value::Array(vec![Value::from(8)])),
    ]);
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("not msgpack", vec![0xc1, 0x00, 0xff], "not msgpack"),
        (
            "not a map",
            codec::to_bytes(&Value::from(7)),
            "not a msgpack map",
        ),
        (
            "missing state",
            codec::to_bytes(&codec::message(vec![("prompt", Value::from("x"))])),
            "`observation/state` is missing",
        ),
        (
            "missing prompt",
            codec::to_bytes(&codec::message(vec![(
                "observation/state",
                state_array(codec::Dtype::F64, vec![8], f64s(&START)),
            )])),
            "`prompt` is missing",
        ),
        (
            "int state",
            with_state(Array::i64(vec![8], &[1; 8]).to_value()),
            "not a float array",
        ),
        (
            "strings as state",
            with_state(Value::Array(vec![Value::from("a"); 8])),
            "observation/state",
        ),
        (
            "short state",
            with_state(state_array(codec::Dtype::F64, vec![7], f64s(&START[..7]))),
            "shape [7], expected [8]",
        ),
        ("str keys", with_state(str_keyed), "str keys"),
        (
            "NaN state",
            with_state(state_array(
                codec::Dtype::F64,
                vec![8],
                f64s(&[f64::NAN, 0.0, 1.0, 0.0, 0.0, 0.0, 0.04, -0.04]),
            )),
            "not finite",
        ),
        (
            "prompt not a string",
            codec::to_bytes(&codec::message(vec![
                (
                    "observation/state",
                    state_array(codec::Dtype::F64, vec![8], f64s(&START)),
                ),
                ("prompt", Value::from(3)),
            ])),
            "`prompt`: a int, not a str",
        ),
    ];
    for (what, bytes, expect) in cases {
        let mut ws = connect(&server);
        metadata(&mut ws);
        let text = ask(&mut ws, bytes).expect_err(what);
        assert!(
            text.starts_with("hymes: bad request") && text.contains(expect),
            "{what}: {text}"
        );
        // The session is closed after the reason.
        assert!(
            matches!(ws.read(), Ok(Message::Close(_)) | Err(_)),
            "{what}: the session was not closed"
        );
        let mut healthy = connect(&server);
        metadata(&mut healthy);
        ask(&mut healthy, libero_request(&START, "lift")).expect("the server still serves");
    }
}

#[test]
fn a_text_frame_is_refused() {
    let (server, _events) = start(|_| {});
    let mut ws = connect(&server);
    metadata(&mut ws);
    ws.send(Message::text("hello")).expect("send");
    match ws.read().expect("reply") {
        Message::Text(t) => assert!(t.contains("binary msgpack"), "{t}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn an_oversized_frame_is_refused_with_its_reason() {
    let (server, _events) = start(|c| c.max_frame_bytes = 1 << 20);
    let mut ws = connect(&server);
    metadata(&mut ws);
    let text = ask(&mut ws, vec![0u8; 3 << 20]).expect_err("too large");
    assert!(text.contains("frame too large"), "{text}");
    let mut healthy = connect(&server);
    metadata(&mut healthy);
    ask(&mut healthy, libero_request(&START, "lift")).expect("still serving");
}

#[test]
fn sessions_past_the_bound_are_refused_and_others_keep_their_memory() {
    let (server, _events) = start(|c| c.max_sessions = 2);
    let mut a = connect(&server);
    metadata(&mut a);
    let mut b = connect(&server);
    metadata(&mut b);
    let mut c = connect(&server);
    match c.read().expect("a frame") {
        Message::Text(t) => assert!(t.starts_with("hymes: too many sessions"), "{t}"),
        other => panic!("expected the refusal, got {other:?}"),
    }
    for n in 1..=3 {
        let ra = ask(&mut a, libero_request(&START, "a")).expect("a");
        assert_eq!(counter(&ra, "requests"), n);
    }
    let rb = ask(&mut b, libero_request(&START, "b")).expect("b");
    assert_eq!(counter(&rb, "requests"), 1, "b's memory is its own");
    drop(a);
    // Once a session closes, a new one is served.
    let served = (0..50).any(|_| {
        std::thread::sleep(Duration::from_millis(50));
        let mut d = connect(&server);
        matches!(d.read(), Ok(Message::Binary(_)))
    });
    assert!(
        served,
        "a place freed by a closed session was not given out"
    );
}

#[test]
fn concurrent_sessions_each_keep_their_own_memory() {
    let (server, _events) = start(|_| {});
    let server = &server;
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..16)
            .map(|i| {
                scope.spawn(move || {
                    let mut ws = connect(server);
                    let m = metadata(&mut ws);
                    let session = codec::get_u64(&m, "session").expect("session id");
                    for n in 1..=3 {
                        let reply = ask(&mut ws, libero_request(&START, &format!("task {i}")))
                            .expect("reply");
                        assert_eq!(counter(&reply, "requests"), n);
                        assert_eq!(hymes_field(&reply, "session").as_u64(), Some(session));
                    }
                    session
                })
            })
            .collect();
        let mut ids: Vec<u64> = handles
            .into_iter()
            .map(|h| h.join().expect("joins"))
            .collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), 16, "every session its own id");
    });
}

fn http_get(server: &Server, path: &str) -> String {
    let mut s = TcpStream::connect(server.addr()).expect("tcp");
    s.set_read_timeout(Some(Duration::from_secs(10)))
        .expect("timeout");
    write!(s, "GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").expect("write");
    let mut out = String::new();
    s.read_to_string(&mut out).expect("read");
    out
}

#[test]
fn healthz_answers_200_and_other_paths_404() {
    let (server, _events) = start(|_| {});
    let ok = http_get(&server, "/healthz");
    assert!(ok.starts_with("HTTP/1.1 200 OK"), "{ok}");
    assert!(ok.contains("\"status\":\"ok\""), "{ok}");
    let missing = http_get(&server, "/nope");
    assert!(missing.starts_with("HTTP/1.1 404"), "{missing}");
}

#[test]
fn the_api_key_is_required_when_set() {
    let (server, _events) = start(|c| c.api_key = Some("k3y".into()));
    match connect_with(&server, None) {
        Err(tungstenite::Error::Http(response)) => {
            assert_eq!(response.status().as_u16(), 401)
        }
        other => panic!("expected 401 without a key, got {:?}", other.map(|_| ())),
    }
    assert!(matches!(
        connect_with(&server, Some("wrong")),
        Err(tungstenite::Error::Http(_))
    ));
    let mut ws = connect_with(&server, Some("k3y")).expect("the right key connects");
    metadata(&mut ws);
    ask(&mut ws, libero_request(&START, "lift")).expect("served");
}

#[test]
fn a_recorded_session_is_a_trace_with_its_steps() {
    let dir = std::env::temp_dir().join(format!("hymes-serve-record-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (server, _events) = start(|c| c.record = Some(dir.clone()));
    {
        let mut ws = connect(&server);
        let m = metadata(&mut ws);
        let session = codec::get_u64(&m, "session").expect("id");
        for _ in 0..4 {
            ask(&mut ws, libero_request(&START, "lift")).expect("served");
        }
        ws.close(None).expect("close");
        let _ = ws.read();
        let path = dir.join(format!("session-{session}.mcap"));
        let read = (0..100).find_map(|_| {
            std::thread::sleep(Duration::from_millis(50));
            hymes_loop::TraceReader::open(&path).ok()
        });
        let trace = read.expect("the session's trace reads back");
        assert_eq!(trace.episodes.len(), 1);
        let episode = &trace.episodes[0];
        assert_eq!(episode.meta.instruction, "lift");
        // Each request closes the step before it; the last chunk's state never came back.
        assert_eq!(episode.steps.len(), 3, "4 requests close 3 steps");
        assert!(
            episode.steps.iter().any(|s| s.query.is_some()),
            "PACE queried"
        );
        // The trace replays: the same program judges the recorded evidence the same way.
        let mut program = Sandbox::new(Limits::default())
            .expect("sandbox")
            .load(&hymes_tests::fixtures().bytes("lift"))
            .expect("lift");
        let report = hymes_loop::replay(&mut program, &trace.run, episode);
        assert_eq!(report.replayed_steps, 3);
        assert!(
            report.divergence.is_none() && report.error.is_none(),
            "{report:?}"
        );
    }
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A hostile program's failure ends its own session with the reason; a session it serves well
/// (its "behave" instruction) goes on beside it.
#[test]
fn a_failing_program_ends_its_session_with_the_reason_and_no_other() {
    for (fixture, why) in [("panic", "the plan is lost"), ("loop", "")] {
        let (server, _events) = start_with(fixture, |_| {});
        let mut good = connect(&server);
        metadata(&mut good);
        ask(&mut good, libero_request(&START, "behave")).expect("a program that behaves");
        let mut bad = connect(&server);
        metadata(&mut bad);
        let started = std::time::Instant::now();
        let text = ask(&mut bad, libero_request(&START, "misbehave")).expect_err(fixture);
        assert!(
            text.starts_with("hymes: session")
                && text.contains("the program failed")
                && text.contains(why),
            "{fixture}: {text}"
        );
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "{fixture}: the failure took {:?}",
            started.elapsed()
        );
        assert!(
            matches!(bad.read(), Ok(Message::Close(_)) | Err(_)),
            "{fixture}: the failed session was not closed"
        );
        for _ in 0..2 {
            ask(&mut good, libero_request(&START, "behave")).expect("the other session goes on");
        }
    }
}

/// A LIBERO-shaped request (no images) with `hymes/keypoints` set to `keypoints` (and
/// `hymes/reset` when asked).
fn with_keypoints(keypoints: Option<Value>, reset: bool) -> Vec<u8> {
    let f64s: Vec<u8> = START.iter().flat_map(|x| x.to_le_bytes()).collect();
    let mut pairs = vec![
        (
            "observation/state",
            state_array(codec::Dtype::F64, vec![8], f64s),
        ),
        ("prompt", Value::from("lift")),
    ];
    if let Some(k) = keypoints {
        pairs.push(("hymes/keypoints", k));
    }
    if reset {
        pairs.push(("hymes/reset", Value::from(true)));
    }
    codec::to_bytes(&codec::message(pairs))
}

fn position(p: [f64; 3]) -> Value {
    Array {
        dtype: codec::Dtype::F64,
        shape: vec![3],
        data: p.iter().flat_map(|x| x.to_le_bytes()).collect(),
    }
    .to_value()
}

fn entry(fields: Vec<(&str, Value)>) -> Value {
    codec::message(fields)
}

/// What the program saw of the objects at each request, from the server's events.
fn seen_keypoints(events: &mpsc::Receiver<ServeEvent>) -> Vec<Vec<hymes_runtime::types::Keypoint>> {
    events
        .try_iter()
        .map(|ServeEvent::Request { keypoints, .. }| keypoints)
        .collect()
}

#[test]
fn a_served_program_sees_reported_objects_through_the_tracker() {
    let (server, events) = start(|_| {});
    let mut ws = connect(&server);
    metadata(&mut ws);
    let bowl = [0.10, 0.20, 0.05];
    let requests = [
        // The bowl in view (a bare ndarray); the plate reported out of view, never seen.
        Some(codec::message(vec![
            ("bowl", position(bowl)),
            ("plate", entry(vec![("visible", Value::from(false))])),
        ])),
        // Nothing reported: the bowl stays where it was last seen, not visible.
        None,
        // The bowl again with the detector's own confidence.
        Some(codec::message(vec![(
            "bowl",
            entry(vec![
                ("position", position([0.11, 0.20, 0.05])),
                ("visible", Value::from(true)),
                ("confidence", Value::from(0.3)),
            ]),
        )])),
    ];
    for k in requests {
        ask(&mut ws, with_keypoints(k, false)).expect("a reply");
    }
    // A new episode: nothing reported in it yet exists for its program.
    ask(&mut ws, with_keypoints(None, true)).expect("a reply");
    let seen = seen_keypoints(&events);
    assert_eq!(seen.len(), 4);
    let names =
        |k: &[hymes_runtime::types::Keypoint]| k.iter().map(|k| k.name.clone()).collect::<Vec<_>>();
    assert_eq!(
        names(&seen[0]),
        ["bowl"],
        "the never-seen plate does not exist"
    );
    let at = |k: &hymes_runtime::types::Keypoint| [k.position.x, k.position.y, k.position.z];
    assert_eq!(at(&seen[0][0]), bowl);
    assert!(seen[0][0].visible);
    assert_eq!(names(&seen[1]), ["bowl"]);
    assert!(!seen[1][0].visible, "not reported: out of view");
    assert_eq!(at(&seen[1][0]), bowl, "kept where it was last seen");
    assert!(seen[1][0].confidence < seen[0][0].confidence);
    assert!(seen[2][0].visible);
    assert_eq!(at(&seen[2][0]), [0.11, 0.20, 0.05]);
    assert!((seen[2][0].confidence - 0.3).abs() < 1e-6);
    assert!(
        seen[3].is_empty(),
        "a new episode starts with nothing seen: {:?}",
        seen[3]
    );
}

#[test]
fn a_simulated_detector_errs_on_the_clients_true_positions() {
    let (server, events) = start(|c| c.detector = hymes_env::PerceptionConfig::with_noise(0.005));
    let mut ws = connect(&server);
    metadata(&mut ws);
    let bowl = [0.10, 0.20, 0.05];
    for _ in 0..5 {
        let k = codec::message(vec![("bowl", position(bowl))]);
        ask(&mut ws, with_keypoints(Some(k), false)).expect("a reply");
    }
    let seen = seen_keypoints(&events);
    let off: Vec<f64> = seen
        .iter()
        .filter_map(|k| k.first())
        .map(|k| (k.position.x - bowl[0]).abs() + (k.position.y - bowl[1]).abs())
        .collect();
    assert!(!off.is_empty());
    assert!(
        off.iter().all(|d| *d > 0.0),
        "a biased detector is off: {off:?}"
    );
}

#[test]
fn malformed_keypoints_get_a_text_frame_naming_the_entry() {
    let (server, _events) = start(|_| {});
    let cases: Vec<(&str, Value, &str)> = vec![
        ("not a map", Value::from(3), "`hymes/keypoints`: not a map"),
        (
            "visible not a bool",
            codec::message(vec![("bowl", entry(vec![("visible", Value::from("yes"))]))]),
            "`hymes/keypoints.bowl.visible`: a str, not a bool",
        ),
        (
            "confidence out of range",
            codec::message(vec![(
                "bowl",
                entry(vec![
                    ("position", position([0.0; 3])),
                    ("confidence", Value::from(2.0)),
                ]),
            )]),
            "`hymes/keypoints.bowl.confidence`: 2 is not a number in 0..1",
        ),
        (
            "visible without a position",
            codec::message(vec![("bowl", entry(vec![("visible", Value::from(true))]))]),
            "`hymes/keypoints.bowl.position`: missing",
        ),
        (
            "a position of two numbers",
            codec::message(vec![(
                "bowl",
                Array {
                    dtype: codec::Dtype::F64,
                    shape: vec![2],
                    data: [0.0f64, 0.0].iter().flat_map(|x| x.to_le_bytes()).collect(),
                }
                .to_value(),
            )]),
            "shape [2], expected [3]",
        ),
        (
            "an empty name",
            codec::message(vec![("", position([0.0; 3]))]),
            "an empty name",
        ),
    ];
    for (what, keypoints, expect) in cases {
        let mut ws = connect(&server);
        metadata(&mut ws);
        let text = ask(&mut ws, with_keypoints(Some(keypoints), false)).expect_err(what);
        assert!(
            text.starts_with("hymes: bad request") && text.contains(expect),
            "{what}: {text}"
        );
    }
}

#[test]
fn an_amplifying_frame_is_refused_and_others_are_served_meanwhile() {
    let (server, _events) = start(|_| {});
    // 16 MB (under the frame bound) of a map of 8 million `"" -> nil` entries: decoded whole it
    // would take the server over a gigabyte.
    let n: u32 = 8_000_000;
    let mut bytes = vec![0xdf];
    bytes.extend_from_slice(&n.to_be_bytes());
    for _ in 0..n {
        bytes.extend_from_slice(&[0xa0, 0xc0]);
    }
    let mut hostile = connect(&server);
    metadata(&mut hostile);
    let mut good = connect(&server);
    metadata(&mut good);
    let text = ask(&mut hostile, bytes).expect_err("refused");
    assert!(
        text.starts_with("hymes: bad request") && text.contains("more than 65536 values"),
        "{text}"
    );
    ask(&mut good, libero_request(&START, "lift")).expect("the good client is served");
}

/// A handshake carrying `Origin: origin`, as a browser's page makes it.
fn connect_from(server: &Server, origin: &str) -> Result<Socket, tungstenite::Error> {
    let stream = TcpStream::connect(server.addr()).expect("tcp");
    stream
        .set_read_timeout(Some(Duration::from_secs(30)))
        .expect("timeout");
    let mut request = tungstenite::client::IntoClientRequest::into_client_request(format!(
        "ws://{}/",
        server.addr()
    ))?;
    request
        .headers_mut()
        .insert("origin", origin.parse().expect("header"));
    tungstenite::client(request, stream)
        .map(|(ws, _)| ws)
        .map_err(|e| match e {
            tungstenite::HandshakeError::Failure(e) => e,
            tungstenite::HandshakeError::Interrupted(_) => {
                tungstenite::Error::Io(std::io::ErrorKind::WouldBlock.into())
            }
        })
}

#[test]
fn a_web_page_cannot_connect_unless_its_origin_is_allowed() {
    let (server, _events) = start(|c| c.allowed_origins = vec!["https://lab.example".into()]);
    match connect_from(&server, "http://evil.example") {
        Err(tungstenite::Error::Http(response)) => assert_eq!(response.status().as_u16(), 403),
        other => panic!("a cross-origin page connected: {:?}", other.map(|_| ())),
    }
    let mut ws = connect_from(&server, "https://lab.example").expect("an allowed origin");
    metadata(&mut ws);
    ask(&mut ws, libero_request(&START, "lift")).expect("served");
    // Clients that are not browsers send no Origin and are served as before.
    let mut plain = connect(&server);
    metadata(&mut plain);
    ask(&mut plain, libero_request(&START, "lift")).expect("served");
}

#[test]
fn a_huge_prompt_or_keypoint_map_is_refused() {
    let (server, _events) = start(|_| {});
    let mut ws = connect(&server);
    metadata(&mut ws);
    let long = "x".repeat(10 << 20);
    let text = ask(&mut ws, libero_request(&START, &long)).expect_err("refused");
    assert!(
        text.contains("`prompt`: 10485760 bytes, more than the 4096 allowed"),
        "{text}"
    );
    let many = Value::Map(
        (0..300)
            .map(|i| (Value::from(format!("k{i}")), position([0.0; 3])))
            .collect(),
    );
    let mut ws = connect(&server);
    metadata(&mut ws);
    let text = ask(&mut ws, with_keypoints(Some(many), false)).expect_err("refused");
    assert!(text.contains("300 entries, more than 256"), "{text}");
    let long_name = codec::message(vec![(&*"n".repeat(200), position([0.0; 3]))]);
    let mut ws = connect(&server);
    metadata(&mut ws);
    let text = ask(&mut ws, with_keypoints(Some(long_name), false)).expect_err("refused");
    assert!(
        text.contains("a name of 200 bytes, more than 128"),
        "{text}"
    );
}

#[test]
fn a_connection_that_never_upgrades_is_dropped() {
    let (server, _events) = start(|_| {});
    let mut silent = TcpStream::connect(server.addr()).expect("tcp");
    silent
        .set_read_timeout(Some(Duration::from_secs(20)))
        .expect("timeout");
    let started = std::time::Instant::now();
    let mut buf = [0u8; 16];
    let n = silent.read(&mut buf).unwrap_or(0);
    assert_eq!(n, 0, "the server closed the silent connection");
    let waited = started.elapsed();
    assert!(
        waited >= Duration::from_secs(4) && waited < Duration::from_secs(8),
        "dropped after {waited:?} (the bound is hymes_serve::UPGRADE_TIMEOUT)"
    );
}

/// Sends a ping every 100 ms until the server sends a text frame (its reason) or `within` passes.
fn ping_until_text(ws: &mut Socket, within: Duration) -> Option<String> {
    ws.get_mut()
        .set_read_timeout(Some(Duration::from_millis(100)))
        .expect("timeout");
    let started = std::time::Instant::now();
    while started.elapsed() < within {
        let _ = ws.send(Message::Ping(vec![1].into()));
        match ws.read() {
            Ok(Message::Text(t)) => return Some(t.to_string()),
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => return None,
        }
    }
    None
}

#[test]
fn pings_do_not_keep_a_session_alive() {
    // Only pings from the start: dropped at the first-request bound.
    let (first, _events) = start(|c| c.first_request_timeout = Duration::from_secs(1));
    let mut ws = connect(&first);
    metadata(&mut ws);
    let text = ping_until_text(&mut ws, Duration::from_secs(10)).expect("a reason");
    assert!(
        text.contains("no request within 1 s of connecting"),
        "{text}"
    );
    // One request, then only pings: dropped at the idle bound (the first request has all the
    // time a loaded machine may take to send it).
    let (server, _events) = start(|c| c.idle_timeout = Duration::from_secs(1));
    let mut ws = connect(&server);
    metadata(&mut ws);
    ask(&mut ws, libero_request(&START, "lift")).expect("served");
    let text = ping_until_text(&mut ws, Duration::from_secs(10)).expect("a reason");
    assert!(text.contains("idle for 1 s (no request)"), "{text}");
    // The slots are free again.
    let mut again = connect(&server);
    metadata(&mut again);
    ask(&mut again, libero_request(&START, "lift")).expect("served");
}

/// A websocket to `server` from the local address `from` (127.0.0.x), its socket's receive
/// buffer `recv_buffer` bytes when given.
fn connect_socket(server: &Server, from: &str, recv_buffer: Option<u32>) -> Socket {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a runtime");
    let stream = runtime.block_on(async {
        let socket = tokio::net::TcpSocket::new_v4().expect("socket");
        socket
            .bind(format!("{from}:0").parse().expect("addr"))
            .expect("bind");
        if let Some(bytes) = recv_buffer {
            socket.set_recv_buffer_size(bytes).expect("buffer");
        }
        socket.connect(server.addr()).await.expect("connect")
    });
    let stream = stream.into_std().expect("std");
    stream.set_nonblocking(false).expect("blocking");
    stream
        .set_read_timeout(Some(Duration::from_secs(30)))
        .expect("timeout");
    let request = tungstenite::client::IntoClientRequest::into_client_request(format!(
        "ws://{}/",
        server.addr()
    ))
    .expect("request");
    tungstenite::client(request, stream)
        .map(|(ws, _)| ws)
        .unwrap_or_else(|e| panic!("handshake: {e}"))
}

fn connect_from_address(server: &Server, from: &str) -> Socket {
    connect_socket(server, from, None)
}

#[test]
fn one_address_cannot_take_every_session() {
    let (server, _events) = start(|c| c.max_sessions_per_peer = 2);
    let mut held = Vec::new();
    for _ in 0..2 {
        let mut ws = connect_from_address(&server, "127.0.0.1");
        metadata(&mut ws);
        held.push(ws);
    }
    let mut third = connect_from_address(&server, "127.0.0.1");
    match third.read() {
        Ok(Message::Text(t)) => assert!(
            t.contains(
                "too many sessions from 127.0.0.1: 2 are being served (2 at most from one address)"
            ),
            "{t}"
        ),
        other => panic!("the third session from one address was served: {other:?}"),
    }
    // Another address is served meanwhile.
    let mut other = connect_from_address(&server, "127.0.0.2");
    metadata(&mut other);
    ask(&mut other, libero_request(&START, "lift")).expect("served");
    // A slot freed is a slot again.
    drop(held.pop());
    std::thread::sleep(Duration::from_millis(300));
    let mut again = connect_from_address(&server, "127.0.0.1");
    metadata(&mut again);
}

#[test]
fn healthz_without_the_key_says_only_that_it_lives() {
    let (server, _events) = start(|c| c.api_key = Some("k3y".into()));
    let ok = http_get(&server, "/healthz");
    assert!(ok.starts_with("HTTP/1.1 200 OK"), "{ok}");
    assert!(ok.ends_with("{\"status\":\"ok\"}"), "{ok}");
}

#[test]
fn a_client_that_stops_reading_loses_its_session() {
    // One session at a time: the stalled client's slot is the only one.
    let (server, _events) = start(|c| c.max_sessions = 1);
    // A small receive window: the replies it never reads fill it soon.
    let mut stalled = connect_socket(&server, "127.0.0.1", Some(4096));
    metadata(&mut stalled);
    stalled
        .get_mut()
        .set_write_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    // Ask and never read, until the server has stopped taking requests for 2 s: it is blocked
    // on a reply the client does not take (a send that fails leaves its frame buffered; the next
    // flush goes on with it).
    let asked = std::time::Instant::now();
    let bytes = with_keypoints(None, false);
    let mut sent = 0;
    let mut stuck_since: Option<std::time::Instant> = None;
    while asked.elapsed() < Duration::from_secs(60) {
        let went = match stuck_since {
            None => stalled.send(Message::binary(bytes.clone())).is_ok(),
            Some(_) => stalled.flush().is_ok(),
        };
        if went {
            sent += 1;
            stuck_since = None;
        } else if stuck_since
            .get_or_insert_with(std::time::Instant::now)
            .elapsed()
            > Duration::from_secs(2)
        {
            break;
        }
    }
    assert!(sent > 0);
    // Meanwhile its slot is taken; within the send bound (10 s) and some, the server drops it.
    let started = std::time::Instant::now();
    loop {
        let mut ws = connect(&server);
        match ws.read() {
            Ok(Message::Binary(_)) => break,
            Ok(Message::Text(t)) => assert!(t.contains("too many sessions"), "{t}"),
            other => panic!("unexpected {other:?}"),
        }
        assert!(
            started.elapsed() < Duration::from_secs(90),
            "the stalled session still holds its slot after {:?} ({sent} requests sent)",
            started.elapsed()
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    eprintln!(
        "{sent} requests sent unread; the slot was free again {:?} after the client stalled",
        started.elapsed()
    );
    drop(stalled);
}
