//! The client and the remote seam against the toy server (an exact, known field): hymes's
//! integration through the protocol, guidance under both time conventions, and every failure
//! the loop must survive, each a typed error.

mod support;

use std::time::Duration;

use hymes_policy::{FieldError, MotorPolicy, PolicyObservation, RgbFrame, TimeConvention};
use hymes_remote::toy::{Fault, FaultKind, ToyConfig, ToyServer};
use hymes_remote::{RemoteError, RemotePolicy, Timeouts};
use support::{HOME, integrate};

fn frame() -> RgbFrame {
    RgbFrame {
        width: 224,
        height: 224,
        rgb: vec![90; 224 * 224 * 3],
    }
}

fn noise(n: usize, seed: u32) -> Vec<f32> {
    (0..n)
        .map(|i| (((i as u32 * 7 + seed * 13) % 11) as f32 - 5.0) / 5.0)
        .collect()
}

fn open(config: ToyConfig) -> (ToyServer, RemotePolicy) {
    let server = ToyServer::start(config).expect("toy server");
    let policy = RemotePolicy::open(&server.url, Timeouts::default()).expect("connects");
    (server, policy)
}

#[test]
fn the_metadata_becomes_the_loops_spec() {
    let (_server, policy) = open(ToyConfig::default());
    let spec = policy.spec();
    assert_eq!((spec.horizon, spec.action_dim, spec.field_dim), (16, 6, 32));
    assert_eq!(spec.steps, 10);
    assert_eq!(spec.convention, TimeConvention::NoiseAtOne);
    assert_eq!(spec.needs.state, Some(6));
    assert_eq!(spec.needs.cameras.len(), 1);
    assert_eq!(spec.needs.cameras[0].name, "observation.images.base");
    assert!(!spec.fixed_batch);
    assert_eq!(spec.normalization.dim(), 32);
    assert_eq!(policy.max_batch(), Some(8));
}

#[test]
fn unsteered_integration_through_the_protocol_is_the_models_own() {
    for time in [TimeConvention::NoiseAtOne, TimeConvention::NoiseAtZero] {
        let (server, mut policy) = open(ToyConfig {
            time,
            ..ToyConfig::default()
        });
        let (x, _) = chunk(&mut policy, None).expect("a chunk");
        // The server's own integration of the same noise from the same prefix.
        let eps = noise(16 * 32, 3);
        let reference = policy
            .reference_sample(&eps)
            .expect("a remote policy has one")
            .expect("sample");
        let worst = x
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "{time:?}: max difference {worst}");
        // The toy's flow ends on the state: the arm would hold.
        let row = server.data_row(&HOME);
        for (t, got) in x.chunks(32).enumerate() {
            for (k, (g, want)) in got.iter().zip(&row).enumerate() {
                assert!(
                    (f64::from(*g) - want).abs() < 1e-4,
                    "{time:?}: row {t} column {k}: {g} vs {want}"
                );
            }
        }
        let stats = server.stats();
        assert_eq!(
            (stats.prefixes, stats.velocities, stats.samples),
            (1, 10, 1)
        );
        assert_eq!(stats.prompts, vec!["pick the butter".to_string()]);
    }
}

#[test]
fn guidance_raises_r_under_either_time_convention_and_its_sign_matters() {
    for time in [TimeConvention::NoiseAtOne, TimeConvention::NoiseAtZero] {
        let (_server, mut policy) = open(ToyConfig {
            time,
            ..ToyConfig::default()
        });
        let (_, r0) = chunk(&mut policy, None).expect("unsteered");
        let (_, up) = chunk(&mut policy, Some(2.0)).expect("steered");
        let (_, down) = chunk(&mut policy, Some(-2.0)).expect("steered the wrong way");
        assert!(
            up > r0 + 1e-3,
            "{time:?}: lambda 2 gives R {up}, unsteered {r0}"
        );
        assert!(
            down < r0 - 1e-3,
            "{time:?}: lambda -2 gives R {down}, unsteered {r0}"
        );
    }
}

/// The server fails at the 3rd velocity request: the call fails typed, the policy drops the
/// connection, and (unless the server is gone) the next chunk works on a new one.
fn fault(kind: FaultKind, timeouts: Timeouts) -> (String, Result<(), FieldError>, usize) {
    let server = ToyServer::start(ToyConfig {
        fault: Some(Fault { at: 3, kind }),
        ..ToyConfig::default()
    })
    .expect("toy server");
    let mut policy = RemotePolicy::open(&server.url, timeouts).expect("connects");
    let e = chunk(&mut policy, None).expect_err("the fault surfaces");
    let FieldError::Remote(message) = e else {
        panic!("{kind:?}: not a remote failure: {e}")
    };
    let after = chunk(&mut policy, None).map(|_| ());
    (message, after, server.stats().connections)
}

#[test]
fn a_server_that_closes_mid_chunk_fails_typed_and_the_next_chunk_reconnects() {
    let (message, after, connections) = fault(FaultKind::Close, Timeouts::default());
    assert!(message.contains("closed the connection"), "{message}");
    after.expect("the next chunk runs on a new connection");
    assert_eq!(connections, 2);
}

#[test]
fn a_server_that_goes_away_fails_typed_and_stays_failed() {
    let (message, after, _) = fault(FaultKind::Kill, Timeouts::default());
    assert!(message.contains("closed the connection"), "{message}");
    let Err(FieldError::Remote(again)) = after else {
        panic!("a dead server cannot serve: {after:?}")
    };
    assert!(again.contains("cannot connect"), "{again}");
}

#[test]
fn malformed_misshapen_and_non_finite_replies_and_error_replies_are_typed() {
    for (kind, says) in [
        (FaultKind::Malformed, "not msgpack"),
        (
            FaultKind::WrongShape,
            "has shape [1, 16, 31], expected [1, 16, 32]",
        ),
        (FaultKind::NonFinite, "non-finite number at 0"),
        (
            FaultKind::Error,
            "error internal: the toy field fails on request",
        ),
        // Refused by the value budget before anything is built.
        (FaultKind::Amplify, "more than 65536 values"),
        // The server's words escaped: no escape sequence, no line a CI runner would obey.
        (
            FaultKind::HostileText,
            "\\u{1b}]0;owned\\u{7}\\u{a}::error::forged",
        ),
    ] {
        let (message, after, _) = fault(kind, Timeouts::default());
        assert!(message.contains(says), "{kind:?}: {message}");
        after.unwrap_or_else(|e| panic!("{kind:?}: the next chunk fails too: {e}"));
    }
}

#[test]
fn a_slow_server_past_the_timeout_fails_typed() {
    let timeouts = Timeouts {
        connect: Duration::from_secs(5),
        request: Duration::from_millis(200),
    };
    let started = std::time::Instant::now();
    let (message, after, _) = fault(FaultKind::Slow(Duration::from_millis(1500)), timeouts);
    assert!(
        message.contains("no reply to `velocity` within 200 ms"),
        "{message}"
    );
    after.expect("the next chunk is in time");
    assert!(started.elapsed() < Duration::from_secs(10));
}

#[test]
fn nobody_listening_and_wss_are_clear_errors() {
    // A port nobody listens on: bind one, note it, free it.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let e = RemotePolicy::open(&format!("ws://127.0.0.1:{port}"), Timeouts::default())
        .expect_err("nobody there");
    assert!(matches!(e, RemoteError::Connect { .. }), "{e}");
    let e = RemotePolicy::open("wss://127.0.0.1:1", Timeouts::default()).expect_err("no TLS");
    assert!(e.to_string().contains("use ws://"), "{e}");
}

#[test]
fn an_observation_the_server_cannot_take_is_refused_before_sending() {
    let (server, mut policy) = open(ToyConfig::default());
    let small = [RgbFrame {
        width: 8,
        height: 8,
        rgb: vec![0; 8 * 8 * 3],
    }];
    let rows = [PolicyObservation {
        vector: &[],
        state: &HOME,
        frames: &small,
        instruction: "x",
    }];
    let e = policy.condition(&rows).expect_err("wrong frame size");
    assert!(e.to_string().contains("camera frame bytes"), "{e}");
    let frames = [frame()];
    let nine = vec![
        PolicyObservation {
            vector: &[],
            state: &HOME,
            frames: &frames,
            instruction: "x",
        };
        9
    ];
    let e = policy.condition(&nine).expect_err("over max_batch");
    assert!(e.to_string().contains("at most 8"), "{e}");
    assert_eq!(server.stats().prefixes, 0);
}

/// One chunk through the server, conditioned on HOME: the chunk (model space, all columns) and R.
fn chunk(policy: &mut RemotePolicy, lambda: Option<f64>) -> Result<(Vec<f32>, f64), FieldError> {
    let spec = policy.spec().clone();
    let eps = noise(spec.horizon * spec.field_dim, 3);
    integrate(policy, &frame(), "pick the butter", &eps, lambda)
}
