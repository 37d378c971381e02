//! The episode loop (hymes-loop): failure handling, determinism, modes. Needs ONNX Runtime
//! (scripts/setup-onnxruntime) for the committed arena policy.

use hymes_arena::{ArenaSimulator, Task};
use hymes_loop::record::Mode;
use hymes_loop::{Actor, Job, LoopConfig, LoopError, RunSetup, jobs, run};
use hymes_runtime::Program;

use crate::hostile::{load, relaxed};

fn transfer() -> Task {
    Task::by_id("transfer-butter-cheese-plate").unwrap()
}

/// A short episode budget keeps these tests quick: they are about the loop, not the score.
fn short(task: Task, steps: u32) -> Task {
    Task {
        step_limit: steps,
        ..task
    }
}

fn setup<'a>(
    simulator: &'a ArenaSimulator,
    program: Option<&'a Program>,
    mode: Mode,
    actor: Actor,
    config: &'a LoopConfig,
) -> RunSetup<'a> {
    RunSetup {
        simulator,
        backends: hymes_loop::Backends::standard(
            POLICY.get_or_init(|| {
                hymes_policy::PolicySource::Folder(hymes_policy::arena_policy_dir())
            }),
            config,
        ),
        program,
        mode,
        actor,
        config,
    }
}

static POLICY: std::sync::OnceLock<hymes_policy::PolicySource> = std::sync::OnceLock::new();

#[test]
fn a_program_failure_ends_its_episode_and_the_run_goes_on() {
    let program = load("midway", relaxed()).unwrap();
    let config = LoopConfig::default();
    let task = short(transfer(), 120);
    let sim = ArenaSimulator::new(vec![task.clone()]);
    let jobs = jobs(&[task.spec()], Some(8), 0);
    let mut seen = 0;
    let outcomes = run(
        setup(&sim, Some(&program), Mode::Hymes, Actor::Policy, &config),
        &jobs,
        |_| {
            seen += 1;
        },
    )
    .unwrap();
    assert_eq!(seen, 8);
    assert_eq!(outcomes.len(), 8, "every episode has an outcome");
    let failed: Vec<_> = outcomes.iter().filter(|o| o.failure.is_some()).collect();
    assert!(
        !failed.is_empty() && failed.len() < 8,
        "about half the episodes fail: {} of 8",
        failed.len()
    );
    for o in &failed {
        let f = o.failure.as_ref().unwrap();
        assert_eq!(f.kind, "panic", "{f:?}");
        assert!(f.message.contains("midway"), "{f:?}");
        // Arena step 40 is control step 10 at 4 executed steps a chunk.
        assert_eq!(f.control_step, 10, "{f:?}");
        assert_eq!(o.ended, "failure");
        assert_eq!(o.control_steps, 10, "nothing runs after the failure");
    }
    for o in outcomes.iter().filter(|o| o.failure.is_none()) {
        assert_eq!(o.ended, "step limit");
        assert_eq!(o.arena_steps, 120);
    }
}

#[test]
fn an_episode_is_the_same_whatever_runs_beside_it() {
    let program = load("counting", relaxed()).unwrap();
    // Before batches had a fixed shape, seed 0 of the button task sampled different numbers
    // beside seed 1 than alone (ONNX Runtime picks kernels by batch size).
    let task = short(Task::by_id("real-button-count").unwrap(), 200);
    let config = LoopConfig {
        workers: 2,
        batch: 4,
        ..LoopConfig::default()
    };
    let sim = ArenaSimulator::new(vec![task.clone()]);
    let all = jobs(&[task.spec()], Some(6), 0);
    let together = run(
        setup(&sim, Some(&program), Mode::Hymes, Actor::Policy, &config),
        &all,
        |_| {},
    )
    .unwrap();
    let alone = |k: usize| Job {
        index: 0,
        ..all[k].clone()
    };
    let single = LoopConfig {
        workers: 1,
        ..config.clone()
    };
    for k in [0, 5] {
        let again = run(
            setup(&sim, Some(&program), Mode::Hymes, Actor::Policy, &single),
            &[alone(k)],
            |_| {},
        )
        .unwrap();
        assert_eq!(together[k].digest, again[0].digest, "seed {k}");
        assert_eq!(together[k].transitions, again[0].transitions, "seed {k}");
    }
    let digests: std::collections::BTreeSet<_> = together.iter().map(|o| &o.digest).collect();
    assert_eq!(digests.len(), 6, "different seeds, different episodes");
}

#[test]
fn hymes_mode_needs_a_program_the_baseline_none() {
    let config = LoopConfig::default();
    let task = short(transfer(), 40);
    let sim = ArenaSimulator::new(vec![task.clone()]);
    let jobs = jobs(&[task.spec()], Some(2), 0);
    let err = run(
        setup(&sim, None, Mode::Hymes, Actor::Policy, &config),
        &jobs,
        |_| {},
    )
    .unwrap_err();
    assert!(matches!(err, LoopError::NoProgram), "{err}");
    let outcomes = run(
        setup(&sim, None, Mode::Baseline, Actor::Policy, &config),
        &jobs,
        |_| {},
    )
    .unwrap();
    assert_eq!(outcomes.len(), 2);
    for o in &outcomes {
        assert_eq!(o.mode, Mode::Baseline);
        assert!(o.failure.is_none() && o.transitions.is_empty());
        assert_eq!(o.arena_steps, 40);
    }
}

#[test]
fn a_missing_policy_is_a_clear_error() {
    let config = LoopConfig::default();
    let task = short(transfer(), 40);
    let sim = ArenaSimulator::new(vec![task.clone()]);
    let jobs = jobs(&[task.spec()], Some(1), 0);
    let missing = hymes_policy::PolicySource::Folder("no/such/policy".into());
    let setup = RunSetup {
        simulator: &sim,
        backends: hymes_loop::Backends::standard(&missing, &config),
        program: None,
        mode: Mode::Baseline,
        actor: Actor::Policy,
        config: &config,
    };
    let err = run(setup, &jobs, |_| {}).unwrap_err();
    assert!(matches!(err, LoopError::Policy { .. }), "{err}");
    assert!(err.to_string().contains("no/such/policy"), "{err}");
}

#[test]
fn a_program_reward_steers_end_to_end_and_its_failure_ends_only_its_episode() {
    let task = short(transfer(), 120);
    let sim = ArenaSimulator::new(vec![task.clone()]);
    let jobs = jobs(&[task.spec()], Some(2), 0);
    let config = LoopConfig::default();
    let run_with = |limits: hymes_runtime::Limits| {
        let program = load("custom-reward", limits).unwrap();
        run(
            setup(&sim, Some(&program), Mode::Hymes, Actor::Policy, &config),
            &jobs,
            |_| {},
        )
        .unwrap()
    };
    // A fresh store per call: the reward never reaches its 100th call, every episode runs out.
    let fresh = hymes_runtime::Limits {
        fresh_store_per_call: true,
        ..relaxed()
    };
    let outcomes = run_with(fresh);
    assert_eq!(outcomes.len(), 2);
    for o in &outcomes {
        assert_eq!(o.failure, None, "{o:?}");
        assert_eq!(o.ended, "step limit");
        assert_eq!(o.arena_steps, 120);
    }
    // One store per episode: the reward refuses at its 100th call, inside the sampler. That ends
    // the episode, typed, before its chunk runs; the run goes on and reports both episodes.
    let outcomes = run_with(relaxed());
    assert_eq!(outcomes.len(), 2);
    for o in &outcomes {
        let f = o
            .failure
            .as_ref()
            .expect("the reward's failure ends the episode");
        assert_eq!(f.kind, "refused", "{f:?}");
        assert_eq!(
            f.message,
            "`reward` returned an error: reward \"lift\" refuses at call 100"
        );
        assert_eq!(o.ended, "failure");
        assert!(o.control_steps < 30, "{o:?}");
    }
}
