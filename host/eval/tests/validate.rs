//! `hymes_eval::validate` called as a library (as `hymes learn` calls it): a bundled program
//! against itself as the reference, the scripted expert moving the arm, one short episode; and
//! the errors that stop a validation before it runs. Needs ONNX Runtime
//! (scripts/setup-onnxruntime) for the committed arena policy.

#![allow(clippy::unwrap_used)]

use hymes_artifact::{SecretKey, TrustPolicy};
use hymes_eval::{
    Candidate, EvalError, InProcess, Status, ValidateSpec, bundled, load_trusted, tasks_for,
    validate,
};
use hymes_loop::Actor;

fn counting() -> Candidate {
    let task = hymes_arena::Task::by_id("real-button-count").unwrap();
    bundled().unwrap().serving(&task).unwrap().candidate()
}

#[test]
fn a_bundled_program_validates_against_itself() {
    let candidate = counting();
    let tasks = tasks_for(&["real-button-count".into()], None, &candidate.name).unwrap();
    let mut spec = ValidateSpec::new(candidate.clone(), tasks);
    spec.episodes = Some(1);
    spec.seed = 20000;
    spec.actor = Actor::Expert;
    spec.min_tsr = 1.0;
    spec.reference = Some(candidate);
    let report = validate(&spec).unwrap();
    let status = |name: &str| report.check(name).unwrap().status;
    assert!(report.passed, "{}", report.to_json());
    assert_eq!(status("load"), Status::Pass);
    assert_eq!(status("trust"), Status::Skip);
    assert_eq!(status("limits"), Status::Pass);
    assert_eq!(status("determinism"), Status::Pass);
    assert_eq!(status("scores"), Status::Pass);
    assert_eq!(status("reference"), Status::Pass);
    assert_eq!(report.outcomes.len(), 1);
    assert_eq!(report.reference_outcomes.len(), 1);
    assert_eq!(report.program.name, "counting.wasm");
    assert_eq!(report.settings.actor, "expert");
    assert_eq!(report.overall().unwrap().tsr, 1.0);
}

/// `hymes learn`'s use: the candidate's episodes recorded for the failure digest, and kept
/// only when it beats the reference by a margin (against itself: a gain of 0, refused).
#[test]
fn a_recorded_validation_writes_the_trace_and_a_min_gain_asks_for_a_better_tsr() {
    let candidate = counting();
    let tasks = tasks_for(&["real-button-count".into()], None, &candidate.name).unwrap();
    let trace = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("eval-record")
        .join("rollouts.mcap");
    let _ = std::fs::remove_file(&trace);
    let mut spec = ValidateSpec::new(candidate.clone(), tasks);
    spec.episodes = Some(1);
    spec.seed = 20000;
    spec.actor = Actor::Expert;
    spec.reference = Some(candidate);
    spec.min_gain = 0.05;
    spec.record = Some(trace.clone());
    let report = validate(&spec).unwrap();
    let reference = report.check("reference").unwrap();
    assert_eq!(reference.status, Status::Fail, "{}", report.to_json());
    assert!(
        reference
            .reason
            .contains("TSR 1.000 is not at least the reference's 1.000 + min gain 0.050"),
        "{}",
        reference.reason
    );
    assert!(!report.passed);
    assert_eq!(report.settings.min_gain, 0.05);
    // The determinism check still compares the recorded run with an unrecorded re-run.
    assert_eq!(report.check("determinism").unwrap().status, Status::Pass);
    let read = hymes_loop::TraceReader::open(&trace).unwrap();
    assert_eq!(read.episodes.len(), 1);
    let episode = &read.episodes[0];
    assert_eq!(episode.meta.index, report.outcomes[0].index);
    assert!(!episode.steps.is_empty(), "every control step is recorded");
    assert_eq!(
        read.run.program.as_ref().map(|p| &p.digest),
        Some(&report.program.digest)
    );
}

#[test]
fn a_bad_rate_stops_the_validation_naming_it() {
    let mut spec = ValidateSpec::new(counting(), vec![]);
    spec.min_tsr = 1.5;
    let e = validate(&spec).unwrap_err();
    assert!(
        matches!(
            e,
            EvalError::Rate {
                name: "min-tsr",
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(e.to_string(), "min-tsr 1.5: a rate between 0 and 1");
}

#[test]
fn an_untrusted_candidate_fails_trust_and_is_never_loaded() {
    let trust = TrustPolicy::new([SecretKey::generate().unwrap().public()]);
    let mut spec = ValidateSpec::new(
        counting(),
        tasks_for(&["real-button-count".into()], None, "c").unwrap(),
    );
    spec.episodes = Some(1);
    spec.trust = Some(trust.clone());
    let report = validate(&spec).unwrap();
    assert!(!report.passed);
    assert_eq!(report.check("trust").unwrap().status, Status::Fail);
    let load = report.check("load").unwrap();
    assert_eq!(load.status, Status::Skip);
    assert!(
        load.reason.contains("trust policy refused"),
        "{}",
        load.reason
    );
    assert!(report.outcomes.is_empty());
    // The same refusal, loading it directly, names the candidate.
    let e = load_trusted(&counting(), Some(&trust), &InProcess).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("counting.wasm: refused by the trust policy"),
        "{e}"
    );
    // And a reference the policy refuses stops the validation.
    spec.candidate = counting();
    spec.reference = Some(Candidate::new("current.wasm", counting().bytes));
    let e = validate(&spec).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("cannot use the reference current.wasm: current.wasm: refused"),
        "{e}"
    );
}

#[test]
fn bytes_that_do_not_load_fail_load_naming_why() {
    let junk = Candidate::new("junk.wasm", b"\0asm\x0d\0\x01\0junk".to_vec());
    let e = load_trusted(&junk, None, &InProcess).unwrap_err();
    assert!(e.to_string().starts_with("junk.wasm: "), "{e}");
    let mut spec = ValidateSpec::new(
        junk,
        tasks_for(&["real-button-count".into()], None, "j").unwrap(),
    );
    spec.episodes = Some(1);
    let report = validate(&spec).unwrap();
    assert_eq!(report.check("load").unwrap().status, Status::Fail);
    assert_eq!(report.check("limits").unwrap().status, Status::Skip);
    assert!(!report.passed);
}
