//! Replay with real programs (the example counting program, and a fixture that never advances) on
//! synthetic evidence: a fingertip that presses the button, lifts, and presses again.

use std::time::Duration;

use hymes_runtime::types::VlmVerdict;
use hymes_runtime::{Limits, Program, Sandbox};

use super::*;
use crate::oracle::StageJudge;
use crate::pace::Pace;
use crate::record::{EpisodeMeta, QueryRecord, RunMeta};
use crate::trace::tests::{episode_meta, evidence, observation, run_meta, step};

const QUESTION: &str = "Is the button pressed down right now?";

fn load(name: &str, limits: Limits) -> Program {
    let bytes = hymes_tests::fixtures().bytes(name);
    Sandbox::new(limits)
        .expect("sandbox")
        .load(&bytes)
        .expect("program loads")
}

/// The default limits with a deadline that parallel tests on two cores cannot hit.
fn relaxed() -> Limits {
    Limits {
        deadline: Duration::from_secs(60),
        ..Limits::default()
    }
}

/// Heights of the fingertip over the button (its top at 0.02 m), one per control step: hover,
/// press, lift, press, lift.
fn heights() -> Vec<f64> {
    let mut z = vec![0.12];
    z.extend([0.0; 5]);
    z.extend([0.12; 3]);
    z.extend([0.0; 5]);
    z.extend([0.12; 2]);
    z
}

/// Run `program` the way the loop does (a query every step; when the stage asks the VLM, it
/// answers done while pressed), recording each step, until its plan is done or the heights run
/// out.
fn record(program: &mut Program, run: &RunMeta) -> RecordedEpisode {
    let mut meta: EpisodeMeta = episode_meta(0);
    let first = std::sync::Arc::new(
        program
            .init(&meta.instruction, &meta.first_observation)
            .expect("init")
            .clone(),
    );
    meta.initial_memory = Some(first.clone());
    let mut memory = first;
    let mut pace = Pace::new(run.settings.pace.clone());
    let mut steps = Vec::new();
    for (i, z) in heights().into_iter().enumerate() {
        let i = i as u32;
        let Some(stage) = memory.plan.get(memory.active as usize).cloned() else {
            break;
        };
        let verdict = stage.verify.question.as_deref().map(|q| (q, z < 0.01));
        let evidence = evidence(i, z, verdict);
        let obs = observation(i + 1, z);
        let switched = crate::stage_switch::stage_switch(
            program,
            &memory,
            &mut pace,
            &stage,
            Some(&evidence),
            &obs,
            None,
        )
        .expect("verify and update");
        let next = switched.next;
        let query = switched.query.expect("a query");
        let (judgment, decision) = (query.judgment, query.decision);
        let mut s = step(i, &memory, &next, z);
        s.event = decision.event;
        s.observation = obs;
        s.query = Some(QueryRecord {
            evidence,
            judgment,
            vlm_asked: None,
            vlm_answers: Vec::new(),
            decision,
        });
        steps.push(s);
        memory = next;
    }
    RecordedEpisode {
        meta,
        steps,
        outcome: None,
    }
}

#[test]
fn the_same_program_reproduces_the_recorded_transitions() {
    let run = run_meta();
    let mut program = load("counting", relaxed());
    let episode = record(&mut program, &run);
    let report = replay(&mut program, &run, &episode);
    assert_eq!(report.start, Start::Recorded);
    assert!(
        report.recorded.len() >= 2,
        "the recording presses more than once: {report:#?}"
    );
    assert!(report.matches(), "{report:#?}");
    assert_eq!(report.replayed, report.recorded);
    assert_eq!(report.replayed_steps, report.recorded_steps);
    // Through a trace file, too.
    let dir = crate::trace::tests::scratch("replay-same");
    let path = dir.join("run.mcap");
    crate::trace::tests::write(&path, std::slice::from_ref(&episode));
    let trace = crate::trace::TraceReader::open(&path).expect("read");
    let report = replay_from(
        &mut program,
        &trace.run,
        &trace.episodes[0],
        Start::Recorded,
    );
    assert!(report.matches(), "{report:#?}");
}

#[test]
fn a_program_that_never_advances_differs_at_the_first_recorded_event() {
    let run = run_meta();
    let mut episode = record(&mut load("counting", relaxed()), &run);
    let first_event = episode
        .steps
        .iter()
        .find(|s| s.event)
        .expect("an event")
        .clone();
    // The fixture's one stage has no rule and no question: VLM verdicts saying done answered
    // another question and must not move it.
    for s in &mut episode.steps {
        if let Some(q) = s.query.as_mut() {
            q.evidence.vlm = Some(VlmVerdict {
                question: QUESTION.into(),
                asked_at: q.evidence.step,
                done: true,
                confidence: 1.0,
            });
        }
    }
    let mut other = load("hashmap", relaxed());
    let report = replay(&mut other, &run, &episode);
    assert_eq!(report.start, Start::Init);
    assert!(report.replayed.is_empty(), "{report:#?}");
    assert!(!report.matches());
    let d = report.divergence.expect("a divergence");
    assert_eq!(d.control_step, first_event.control_step);
    assert_eq!(d.recorded.map(|a| a.index), Some(1));
    assert_eq!(
        d.replayed,
        Some(ActiveStage {
            index: 0,
            name: Some("words".into())
        })
    );
    assert!(report.error.is_none());
}

#[test]
fn a_verdict_about_another_question_is_dropped() {
    use crate::stage_switch::evidence_for;
    let mut program = load("counting", relaxed());
    let meta = episode_meta(0);
    let memory = program
        .init(&meta.instruction, &meta.first_observation)
        .expect("init")
        .clone();
    let mut stage = memory.plan[0].clone();
    let asking = |stage: &mut hymes_runtime::types::Stage, q: Option<&str>| {
        stage.verify.question = q.map(str::to_string);
        stage.clone()
    };
    let recorded = evidence(3, 0.02, Some((QUESTION, true)));
    let same = asking(&mut stage, Some(QUESTION));
    assert_eq!(evidence_for(&same, recorded.clone()), recorded);
    let other = asking(&mut stage, Some("Is the jar open?"));
    assert_eq!(evidence_for(&other, recorded.clone()).vlm, None);
    let none = asking(&mut stage, None);
    assert_eq!(evidence_for(&none, recorded.clone()).vlm, None);
    let unanswered = evidence(3, 0.02, None);
    assert_eq!(evidence_for(&same, unanswered.clone()), unanswered);
}

#[test]
fn program_errors_are_reported_with_their_step() {
    let run = run_meta();
    let episode = record(&mut load("counting", relaxed()), &run);

    // Too little fuel for verify: the first query fails, and the replay stops there.
    let mut starved = load(
        "counting",
        Limits {
            fuel: 2_000,
            ..relaxed()
        },
    );
    let report = replay_from(&mut starved, &run, &episode, Start::Recorded);
    let e = report.error.clone().expect("an error");
    assert_eq!(e.control_step(), Some(0));
    assert!(matches!(
        e,
        ReplayError::Program {
            error: ProgramError::OutOfFuel {
                function: "verify",
                ..
            },
            ..
        }
    ));
    assert_eq!(report.replayed_steps, 0);
    assert_eq!(report.divergence.as_ref().map(|d| d.control_step), Some(0));
    let json = serde_json::to_value(&report).expect("json");
    assert_eq!(json["error"]["program_error"], "out-of-fuel");
    assert_eq!(json["error"]["control_step"], 0);

    // An episode without a recorded s_1 cannot start from it.
    let mut baseline = episode.clone();
    baseline.meta.initial_memory = None;
    let mut program = load("counting", relaxed());
    let report = replay_from(&mut program, &run, &baseline, Start::Recorded);
    assert_eq!(
        report.error,
        Some(ReplayError::NoInitialMemory { episode: 0 })
    );

    // A program whose init refuses the instruction (another family's).
    let mut countless = episode;
    countless.meta.instruction = "move the butter from plate 1 to plate 2".into();
    countless.meta.first_observation.cue = None;
    let report = replay(&mut program, &run, &countless);
    assert!(
        matches!(
            report.error,
            Some(ReplayError::Init(ProgramError::Refused { .. }))
        ),
        "{report:#?}"
    );
}

#[test]
fn a_run_judged_by_the_oracle_replays_with_the_recorded_truth() {
    // The stubborn fixture never judges its stages done; the recorded truth has `first` complete
    // from control step 1 and `second` from step 4, and each stage votes 3 of 5 over one oracle
    // judgment a step (the steps' own memories are another program's: the replay starts from the
    // stubborn program's init).
    let mut program = load("stubborn", relaxed());
    let mut episode = record(&mut load("counting", relaxed()), &run_meta());
    for s in &mut episode.steps {
        let c = s.control_step;
        s.truth = vec![("first".into(), c >= 1), ("second".into(), c >= 4)];
        s.truth_now = vec![c >= 1, c >= 4];
    }
    let mut run = run_meta();
    let pace = replay_from(&mut program, &run, &episode, Start::Init);
    assert!(pace.replayed.is_empty(), "{:?}", pace.replayed);
    run.judge = StageJudge::Oracle;
    let oracle = replay_from(&mut program, &run, &episode, Start::Init);
    let left: Vec<(u32, &str)> = oracle
        .replayed
        .iter()
        .map(|t| (t.control_step, t.stage_left.as_str()))
        .collect();
    assert_eq!(left, [(3, "first"), (6, "second")]);
    assert_eq!(oracle.error, None);
}
