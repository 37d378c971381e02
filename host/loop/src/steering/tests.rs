//! The core on its own, with the example lift program (init binds a target 10 cm above the end
//! effector; select reaches for it; verify holds once the end effector is within 1.5 cm of it).

use std::time::Duration;

use hymes_policy::policy::ActionSpace as PolicyActions;
use hymes_policy::{Needs, Normalization, TimeConvention, Verdict, so101_adapter};
use hymes_runtime::{Limits, Sandbox};

use super::*;
use crate::trace::tests::{evidence, observation};

const SEED: u64 = 7;

fn lift() -> Program {
    let limits = Limits {
        // Parallel tests on two cores must not hit the deadline.
        deadline: Duration::from_secs(60),
        ..Limits::default()
    };
    Sandbox::new(limits)
        .expect("sandbox")
        .load(&hymes_tests::fixtures().bytes("lift"))
        .expect("the lift program loads")
}

fn rules() -> Rules {
    Rules {
        pace: PaceConfig::default(),
        schedule: crate::config::LoopConfig::default().schedule,
        options: GuidanceOptions::default(),
        prompt: Prompt::Task,
    }
}

/// An SO-101 joint-space policy of 4 steps, identity normalisation.
fn spec() -> PolicySpec {
    PolicySpec {
        horizon: 4,
        action_dim: 6,
        field_dim: 6,
        steps: 2,
        convention: TimeConvention::NoiseAtOne,
        normalization: Normalization::identity(6),
        space: PolicyActions::JointPositions,
        delta_scale_m: None,
        gripper: None,
        needs: Needs::default(),
        fixed_batch: false,
    }
}

const HOLD: [f64; 6] = [0.0, -0.3, 0.4, 0.2, 0.0, 0.1];

fn after(step: u32, ee_z: f64) -> After {
    let observation = observation(step, ee_z);
    After {
        arena_step: step,
        time_s: observation.time_s,
        joints: HOLD.to_vec(),
        ee_position: [0.22, 0.06, ee_z],
        gripper: 0.1,
        observation,
        frame: None,
    }
}

#[test]
fn without_a_program_nothing_steers_and_the_noise_is_the_seeds_own() {
    let mut core = Steering::new(None, "lift", SEED, rules());
    assert_eq!(
        core.init(&observation(0, 0.1)).expect("no init to fail"),
        None
    );
    core.select(&observation(0, 0.1))
        .expect("nothing to select");
    let (adapter, spec) = (so101_adapter(), spec());
    let guide = core.guide(&HOLD, &adapter, &spec);
    assert_eq!(guide.noise, Rng::new(SEED).normals(4 * 6));
    assert_eq!(guide.lambda, None);
    assert!(guide.guidance.is_none() && guide.reward.is_none());
}

#[test]
fn a_constraint_selected_again_is_shared_and_steers_with_eq_9s_lambda() {
    let mut core = Steering::new(Some(lift()), "lift", SEED, rules());
    let memory = core
        .init(&observation(0, 0.1))
        .expect("init")
        .expect("memory");
    assert_eq!(core.memory(), Some(&memory));
    let (adapter, spec) = (so101_adapter(), spec());
    let mut constraints = Vec::new();
    for step in 0..2 {
        core.select(&observation(step, 0.1)).expect("select");
        let guide = core.guide(&HOLD, &adapter, &spec);
        let lambda = guide.lambda.expect("a reach steers");
        assert!(lambda > 0.0, "lambda {lambda}");
        assert!(guide.guidance.is_some());
        assert!(guide.reward.is_none(), "no custom reward: no program call");
        let record = core.record(
            StepChunk::unsteered(HOLD.to_vec(), HOLD.to_vec()),
            after(step + 1, 0.1),
        );
        constraints.push(record.constraint.expect("the selected constraint"));
        core.advance();
    }
    assert!(
        Arc::ptr_eq(&constraints[0], &constraints[1]),
        "the same selection is one shared constraint"
    );
}

#[test]
fn r_on_the_sample_is_the_next_residual_and_the_envelope_cuts_the_rows() {
    let mut core = Steering::new(None, "lift", SEED, rules());
    let chunk: Vec<f64> = HOLD.iter().copied().cycle().take(4 * 6).collect();
    let sampled = Sampled {
        chunk: chunk.clone(),
        value: Some(-0.25),
        lambda: Some(3.0),
    };
    let out = core.envelope(sampled, 2, 6, &SafetyEnvelope::so101(), &HOLD);
    assert_eq!(core.residual, 0.25);
    assert_eq!(out.sampled, chunk);
    assert_eq!(out.executed, chunk[..12].to_vec());
    assert_eq!(out.verdict, Verdict::Passed);
    assert_eq!((out.value, out.lambda), (Some(-0.25), Some(3.0)));
    let record = core.record(out, after(1, 0.1));
    assert_eq!(record.envelope, "passed");
    assert_eq!(record.control_step, 0);
}

#[test]
fn the_vote_fires_once_and_the_stage_left_is_a_transition() {
    let mut core = Steering::new(Some(lift()), "lift", SEED, rules());
    core.init(&observation(0, 0.1)).expect("init");
    // The end effector is at the target from the first step on: the stage's vote (3 of 5) fires
    // at the third query, and the plan is done.
    let mut events = Vec::new();
    while !core.plan_done() && core.control_step() < 10 {
        let step = core.control_step();
        core.select(&observation(step, 0.2)).expect("select");
        let mut record = core.record(
            StepChunk::unsteered(HOLD.to_vec(), HOLD.to_vec()),
            after(step + 1, 0.2),
        );
        assert!(core.due(), "the default PACE queries every step");
        let evidence = evidence(step, 0.2, None);
        core.switch(&mut record, Some(evidence), Traffic::default(), None)
            .expect("verify and update");
        let query = record.query.as_ref().expect("a query was due");
        assert!(query.judgment.done, "the end effector is at the target");
        assert_eq!(query.vlm_asked, None);
        if record.event {
            events.push(step);
        }
        assert!(record.memory_after.is_some());
        core.advance();
    }
    assert_eq!(events, vec![2]);
    assert!(core.plan_done());
    assert_eq!(core.transitions(), &[(2, "lift".to_string())]);
    let (fuel_peak, _) = core.peaks();
    assert!(fuel_peak > 0, "program calls are counted");
}
