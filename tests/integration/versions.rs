//! Interface versions side by side: programs written for `hymes:program@0.1.0` and `0.2.0` still
//! run; a program for 0.3.0 (what the Rust SDK builds), which keeps a copy of the memory and
//! gets only what changed, behaves exactly as when it is sent everything at every call, and sees
//! when a VLM question was asked.

use hymes_arena::{TaskKind, registry};
use hymes_loop::{LoopConfig, jobs};
use hymes_runtime::types::{Constraint, Evidence, Target, TermKind, Vec3, VlmVerdict};
use hymes_runtime::{Limits, Program, ProgramError, Sandbox, Version, smoke};
use hymes_tests::fixtures;

use crate::hostile::{load, relaxed};
use crate::programs::expert_episodes;

fn version(major: u32, minor: u32) -> Version {
    Version {
        major,
        minor,
        patch: 0,
    }
}

fn reaches(c: &Constraint) -> Vec<&Target> {
    c.terms
        .iter()
        .filter_map(|t| match &t.kind {
            TermKind::Reach(target) => Some(target),
            _ => None,
        })
        .collect()
}

#[test]
fn a_program_for_interface_0_1_0_still_runs() {
    let mut p = load("v0-1-0", relaxed()).unwrap();
    assert_eq!(p.info().interface, version(0, 1));
    let obs = smoke::observation(0);
    let first = p.init(smoke::INSTRUCTION, &obs).unwrap().clone();
    assert_eq!(first.plan.len(), 2);
    let c = p.select(&obs, smoke::INSTRUCTION).unwrap();
    assert_eq!(reaches(&c), [&Target::Keypoint("button".into())]);

    // Up high: not pressed, and the memory stays.
    let up = p.verify(&smoke::evidence(1)).unwrap();
    assert!(!up.done, "{up:?}");
    assert_eq!(p.update(false, &obs).unwrap(), &first);
    // Down at the button: pressed; update counts it and moves on.
    let mut evidence = smoke::evidence(2);
    for s in &mut evidence.proprio {
        s.ee_position = Vec3 {
            x: 0.2,
            y: 0.0,
            z: 0.02,
        };
    }
    assert!(p.verify(&evidence).unwrap().done);
    let next = p.update(true, &obs).unwrap().clone();
    assert_eq!(next.active, 1);
    assert_eq!(next.counters.len(), 1);
    assert_eq!(
        (next.counters[0].name.as_str(), next.counters[0].value),
        ("presses", 1)
    );
}

/// Evidence at `step` with the tool down at the button or up high, and a VLM answer.
fn pressed_evidence(step: u32, down: bool, vlm: Option<(u32, bool)>) -> Evidence {
    let mut evidence = smoke::evidence(step);
    for s in &mut evidence.proprio {
        s.ee_position = Vec3 {
            x: 0.2,
            y: 0.0,
            z: if down { 0.02 } else { 0.2 },
        };
    }
    evidence.step = step;
    evidence.vlm = vlm.map(|(asked_at, done)| VlmVerdict {
        question: "Is it done?".into(),
        asked_at,
        done,
        confidence: 0.9,
    });
    evidence
}

#[test]
fn a_program_for_interface_0_2_0_still_runs() {
    let mut p = load("v0-2-0", relaxed()).unwrap();
    assert_eq!(p.info().interface, version(0, 2));
    let obs = smoke::observation(0);
    let first = p.init(smoke::INSTRUCTION, &obs).unwrap().clone();
    assert_eq!(first.plan.len(), 2);
    let c = p.select(&obs, smoke::INSTRUCTION).unwrap();
    assert_eq!(reaches(&c), [&Target::Keypoint("button".into())]);

    // Up high, no VLM answer: not pressed, and the memory stays.
    let up = p.verify(&pressed_evidence(1, false, None)).unwrap();
    assert!(!up.done, "{up:?}");
    assert_eq!(p.update(false, &obs).unwrap(), &first);
    // The VLM says pressed (the program never sees when it was asked): done by its word.
    let said = p
        .verify(&pressed_evidence(2, false, Some((1, true))))
        .unwrap();
    assert!(said.done && !said.proprio, "{said:?}");
    assert_eq!(said.reason, "the VLM says pressed");
    let next = p.update(true, &obs).unwrap().clone();
    assert_eq!(next.active, 1);
    assert_eq!(
        (next.counters[0].name.as_str(), next.counters[0].value),
        ("presses", 1)
    );
    // Its own copy follows a memory the host sets.
    let mut back = next.clone();
    back.active = 0;
    p.set_memory(back).unwrap();
    assert!(p.verify(&pressed_evidence(3, true, None)).unwrap().done);
    let again = p.update(true, &obs).unwrap();
    assert_eq!(again.active, 1);
    assert_eq!(again.counters[0].value, 2);
}

#[test]
fn a_0_3_0_program_sees_how_old_a_vlm_answer_is() {
    let mut p = load("vlm-age", relaxed()).unwrap();
    assert_eq!(p.info().interface, version(0, 3));
    let obs = smoke::observation(0);
    p.init(smoke::INSTRUCTION, &obs).unwrap();
    let fresh = p
        .verify(&pressed_evidence(20, false, Some((15, true))))
        .unwrap();
    assert!(fresh.done, "{fresh:?}");
    assert_eq!(fresh.reason, "answer 5 steps old");
    let stale = p
        .verify(&pressed_evidence(30, false, Some((2, true))))
        .unwrap();
    assert!(
        !stale.done,
        "an answer about step 2 is no evidence at step 30"
    );
    assert_eq!(stale.reason, "answer 28 steps old");
    let none = p.verify(&pressed_evidence(21, false, None)).unwrap();
    assert_eq!(none.reason, "no answer");
}

#[test]
fn calls_before_init_say_a_memory_is_needed() {
    for name in ["v0-1-0", "v0-2-0", "counting"] {
        let mut p = load(name, relaxed()).unwrap();
        let obs = smoke::observation(0);
        assert_eq!(
            p.select(&obs, smoke::INSTRUCTION).unwrap_err(),
            ProgramError::NoMemory { function: "select" },
            "{name}"
        );
        assert_eq!(
            p.update(false, &obs).unwrap_err(),
            ProgramError::NoMemory { function: "update" },
            "{name}"
        );
        assert!(p.memory().is_none());
    }
}

#[test]
fn a_0_3_0_program_gets_a_memory_set_by_the_host_and_again_after_a_trap() {
    let mut p = load("counting", relaxed()).unwrap();
    assert_eq!(p.info().interface, version(0, 3));
    let obs = smoke::observation(0);
    let mut memory = p.init(smoke::INSTRUCTION, &obs).unwrap().clone();
    assert!(memory.plan.len() >= 2, "{memory:?}");

    // The host moves the plan on (a replay, a test): the program's next answers follow it.
    memory.active = u32::try_from(memory.plan.len()).unwrap();
    p.set_memory(memory.clone()).unwrap();
    let done = p.verify(&smoke::evidence(1)).unwrap();
    assert!(done.done, "a finished plan is done: {done:?}");
    let now = p.update(false, &obs).unwrap().clone();
    assert_eq!(now.active, memory.active);

    // A memory the program would not be allowed to return is refused and changes nothing.
    let mut bad = memory.clone();
    bad.active = 99;
    assert!(matches!(
        p.set_memory(bad),
        Err(ProgramError::InvalidOutput { .. })
    ));
    assert_eq!(p.memory(), Some(&now));

    // A trap drops the instance; the fresh one gets the memory again and carries on.
    let mut midway = load("midway", relaxed()).unwrap();
    let mut at = smoke::observation(0);
    // midway panics from step 40 in episodes whose first keypoint sits at an even millimetre.
    at.keypoints[0].position.x = 0.2;
    midway.init("wait", &at).unwrap();
    at.step = 40;
    let e = midway.select(&at, "wait").unwrap_err();
    assert!(matches!(e, ProgramError::Panic { .. }), "{e:?}");
    at.step = 39;
    midway
        .select(&at, "wait")
        .expect("the fresh instance has the memory again");
}

#[test]
fn sending_only_what_changed_gives_the_same_episodes_as_sending_everything() {
    let config = LoopConfig {
        record_steps: true,
        ..LoopConfig::default()
    };
    let tasks: Vec<_> = registry()
        .into_iter()
        .filter(|t| matches!(t.kind, TaskKind::Pour { .. } | TaskKind::PressCount { .. }))
        .take(2)
        .collect();
    assert_eq!(tasks.len(), 2);
    let sim = hymes_arena::ArenaSimulator::new(tasks.clone());
    let specs: Vec<_> = tasks.iter().map(hymes_arena::Task::spec).collect();
    let jobs = jobs(&specs, Some(2), 0);
    let bytes = fixtures().bytes("counting");
    let episodes = |limits: Limits| {
        let program: Program = Sandbox::new(limits).unwrap().load(&bytes).unwrap();
        expert_episodes(&sim, &program, &jobs, &config)
    };
    let kept = episodes(relaxed());
    let resent = episodes(Limits {
        fresh_store_per_call: true,
        ..relaxed()
    });
    assert_eq!(kept.len(), jobs.len());
    let mut transitions = 0;
    for (a, b) in kept.iter().zip(&resent) {
        assert_eq!(
            a.outcome.digest, b.outcome.digest,
            "episode {}",
            a.meta.index
        );
        assert_eq!(a.steps.len(), b.steps.len());
        for (x, y) in a.steps.iter().zip(&b.steps) {
            assert_eq!(x.memory_after, y.memory_after, "step {}", x.control_step);
            assert_eq!(x.constraint, y.constraint, "step {}", x.control_step);
        }
        transitions += a.outcome.transitions.len();
    }
    assert!(
        transitions > 0,
        "the expert completes stages: the memories change"
    );
}
