//! hymes's client against LeRobot 0.6.1's own pi0, pi0.5 and SmolVLA (tiny, random weights),
//! served by python/hymes-vla: with lambda = 0 the chunk hymes integrates through `velocity`
//! equals LeRobot's `sample_actions` with the same noise (the server's `sample`) within 1e-5;
//! with a reach constraint guidance raises R under LeRobot's time convention (and lowers it with
//! the sign turned); a server killed mid-chunk, a malformed reply, a wrong shape and a slow
//! server are typed failures.
//!
//! These need the pinned Python 3.12 venv (scripts/setup-vla, several GB). `scripts/test` makes
//! it and sets HYMES_VLA=1; without it each test says it was skipped and why.

mod support;

use std::time::Duration;

use hymes_policy::{FieldError, MotorPolicy, RgbFrame, TimeConvention};
use hymes_remote::{RemotePolicy, Timeouts};
use support::integrate;

/// Starts `scripts/serve-vla ARGS --port 0` and reads its address, or says why not.
fn serve(args: &[&str]) -> Option<hymes_tests::VlaServer> {
    if std::env::var("HYMES_VLA").as_deref() != Ok("1") {
        eprintln!(
            "skipped: HYMES_VLA is not 1 (scripts/test sets it once scripts/setup-vla has made the venv)"
        );
        return None;
    }
    Some(hymes_tests::VlaServer::start(args))
}

fn frame() -> RgbFrame {
    // A gradient, so the vision tower sees more than a flat colour.
    let rgb = (0..224 * 224)
        .flat_map(|i| {
            let (u, v) = (i % 224, i / 224);
            [u as u8, v as u8, ((u + v) / 2) as u8]
        })
        .collect();
    RgbFrame {
        width: 224,
        height: 224,
        rgb,
    }
}

fn noise(n: usize) -> Vec<f32> {
    // Deterministic standard-ish normals (Box-Muller on a fixed sequence).
    (0..n)
        .map(|i| {
            let u1 = ((i * 7919 + 13) % 10007) as f32 / 10007.0 + 1e-4;
            let u2 = ((i * 104_729 + 7) % 10009) as f32 / 10009.0;
            (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
        })
        .collect()
}

fn check_against_sample_actions(model: &str) {
    let Some(served) = serve(&["--model", model, "--tiny"]) else {
        return;
    };
    let mut policy = RemotePolicy::open(&served.url, Timeouts::default()).expect("connects");
    let spec = policy.spec().clone();
    assert_eq!(spec.convention, TimeConvention::NoiseAtOne, "{model}");
    assert_eq!(
        (spec.horizon, spec.action_dim, spec.field_dim),
        (50, 6, 32),
        "{model}"
    );
    let eps = noise(spec.horizon * spec.field_dim);
    let (x, _) = integrate(&mut policy, &frame(), "pick butter", &eps, None).expect("integrates");
    let reference = policy
        .reference_sample(&eps)
        .expect("the server samples")
        .expect("sample_actions");
    let worst = x
        .iter()
        .zip(&reference)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    eprintln!("{model}: max |hymes - sample_actions| = {worst:e}");
    assert!(worst < 1e-5, "{model}: max difference {worst}");
    // Not trivially equal: the chunk moved away from the noise.
    let moved = x
        .iter()
        .zip(&eps)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(moved > 1e-2, "{model}: the chunk is the noise");
}

#[test]
fn tiny_pi0_through_hymes_equals_sample_actions() {
    check_against_sample_actions("pi0");
}

#[test]
fn tiny_pi05_through_hymes_equals_sample_actions() {
    check_against_sample_actions("pi05");
}

#[test]
fn tiny_smolvla_through_hymes_equals_sample_actions() {
    check_against_sample_actions("smolvla");
}

#[test]
fn guidance_raises_r_on_a_lerobot_chunk_and_the_sign_matters() {
    let Some(served) = serve(&["--model", "smolvla", "--tiny"]) else {
        return;
    };
    let mut policy = RemotePolicy::open(&served.url, Timeouts::default()).expect("connects");
    let spec = policy.spec().clone();
    let eps = noise(spec.horizon * spec.field_dim);
    let (_, r0) = integrate(&mut policy, &frame(), "pick butter", &eps, None).expect("unsteered");
    let (_, up) =
        integrate(&mut policy, &frame(), "pick butter", &eps, Some(5.0)).expect("steered");
    let (_, down) = integrate(&mut policy, &frame(), "pick butter", &eps, Some(-5.0))
        .expect("steered the wrong way");
    eprintln!("smolvla: R unsteered {r0:.4}, lambda 5 {up:.4}, lambda -5 {down:.4}");
    assert!(up > r0 + 1e-3, "lambda 5 gives R {up}, unsteered {r0}");
    assert!(down < r0 - 1e-3, "lambda -5 gives R {down}, unsteered {r0}");
}

/// A misbehaving tiny SmolVLA: the first chunk fails with a typed remote error containing
/// `says`.
fn misbehaving(args: &[&str], timeouts: Timeouts, says: &str) {
    let mut all = vec!["--model", "smolvla", "--tiny"];
    all.extend_from_slice(args);
    let Some(served) = serve(&all) else {
        return;
    };
    let mut policy = RemotePolicy::open(&served.url, timeouts).expect("connects");
    let eps = noise(policy.spec().horizon * policy.spec().field_dim);
    match integrate(&mut policy, &frame(), "pick butter", &eps, None) {
        Err(FieldError::Remote(m)) => assert!(m.contains(says), "{args:?}: {m}"),
        other => panic!("{args:?}: not a remote failure: {:?}", other.map(|r| r.1)),
    }
}

#[test]
fn a_lerobot_server_killed_mid_chunk_is_a_typed_failure() {
    misbehaving(
        &["--fault", "exit", "--fault-after", "3"],
        Timeouts::default(),
        "closed the connection",
    );
}

#[test]
fn a_malformed_reply_from_a_lerobot_server_is_a_typed_failure() {
    misbehaving(
        &["--fault", "malformed"],
        Timeouts::default(),
        "not msgpack",
    );
}

#[test]
fn a_wrong_shape_from_a_lerobot_server_is_a_typed_failure() {
    misbehaving(
        &["--fault", "wrong-shape", "--fault-after", "2"],
        Timeouts::default(),
        "has shape [1, 50, 31], expected [1, 50, 32]",
    );
}

#[test]
fn a_slow_lerobot_server_past_the_timeout_is_a_typed_failure() {
    misbehaving(
        &["--delay-ms", "2000"],
        Timeouts {
            connect: Duration::from_secs(60),
            request: Duration::from_millis(500),
        },
        "no reply to `velocity` within 500 ms",
    );
}
