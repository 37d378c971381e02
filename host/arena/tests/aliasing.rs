//! Aliasing, proven on expert trajectories: for every task, two moments whose policy observations
//! are equal (within 1e-4, far below any sensor noise) while the task state differs and the expert's
//! next actions differ. A Markovian policy cannot act right at both; memory can.
//!
//! The moments come from running the experts (with their usual transit noise) on the task's
//! evaluation seeds; nothing is constructed. Each category's witness must differ in the state that
//! the task says must be remembered.
//!
//! Visibility is RoboMemArena's (objects on plates and in the open basket are in view; cabinets
//! hide their contents from the scene camera; a shut microwave hides its contents). Under it some
//! tasks leave their memory state in plain sight: they are listed in [`NO_WITNESS`] with the
//! reason, and the test checks that they really have no witness (so the list cannot hide a
//! regression, nor go stale when the arena changes).

use std::collections::HashMap;

use hymes_arena::{Arena, Category, Expert, GroundTruth, Task, TaskKind, registry};

/// Tasks whose memory state the policy's observation shows, so no aliasing witness exists on
/// expert trajectories. Occlusion is not faked to give them one.
const NO_WITNESS: [(&str, &str); 4] = [
    (
        "transfer-butter-cheese-plate",
        "both objects lie on plates, which show what is on them: which object was transferred is in view",
    ),
    (
        "transfer-pudding-cheese-plate",
        "both objects lie on plates, which show what is on them: which object was transferred is in view",
    ),
    (
        "sequence-butter-popcorn-basket",
        "the open basket shows what was placed; the order is the instruction's, so the next object follows from what is in view",
    ),
    (
        "sequence-cheese-pudding-basket",
        "the open basket shows what was placed; the order is the instruction's, so the next object follows from what is in view",
    ),
];

struct Moment {
    seed: u64,
    step: u32,
    obs: Vec<f32>,
    truth: GroundTruth,
    action: [f64; 6],
}

fn completed(t: &GroundTruth) -> usize {
    t.stages.iter().filter(|(_, d)| *d).count()
}

/// The state the task must remember differs between the two moments (per category).
fn memory_differs(task: &Task, a: &GroundTruth, b: &GroundTruth) -> bool {
    match (&task.category, &task.kind) {
        (Category::Counting, _) => a.pours != b.pours,
        (_, TaskKind::PressCount { .. }) => a.presses != b.presses,
        (_, TaskKind::ObservePick) => a.hidden != b.hidden,
        (Category::Occlusion, _) => a.hidden.get("origin") != b.hidden.get("origin"),
        _ => completed(a) != completed(b),
    }
}

fn moments(task: &Task) -> Vec<Moment> {
    let mut out = Vec::new();
    for seed in 0..u64::from(task.episodes.min(12)) {
        let mut arena = Arena::new(task, seed);
        let mut expert = Expert::new(&arena);
        while !arena.is_done() && !expert.is_finished() {
            let action = expert.act(&arena);
            out.push(Moment {
                seed,
                step: arena.step_index(),
                obs: arena.policy_observation().to_vec(),
                truth: arena.ground_truth(),
                action,
            });
            arena.step(&action);
        }
    }
    out
}

fn find_witness(task: &Task) -> Option<String> {
    let moments = moments(task);
    let mut buckets: HashMap<Vec<i64>, Vec<usize>> = HashMap::new();
    for (k, m) in moments.iter().enumerate() {
        let key = m
            .obs
            .iter()
            .map(|v| (f64::from(*v) * 1e4).round() as i64)
            .collect();
        buckets.entry(key).or_default().push(k);
    }
    let mut keys: Vec<&Vec<i64>> = buckets.keys().collect();
    keys.sort();
    for key in keys {
        let ks = &buckets[key];
        for (i, &a) in ks.iter().enumerate() {
            for &b in &ks[i + 1..] {
                let (ma, mb) = (&moments[a], &moments[b]);
                let obs_gap = ma
                    .obs
                    .iter()
                    .zip(&mb.obs)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f32::max);
                let act_gap = ma
                    .action
                    .iter()
                    .zip(&mb.action)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f64::max);
                if obs_gap <= 1e-4 && act_gap > 1e-3 && memory_differs(task, &ma.truth, &mb.truth) {
                    return Some(format!(
                        "{}: seed {} step {} (stages {}, pours {:?}, presses {}, {:?}) vs seed {} step {} (stages {}, pours {:?}, presses {}, {:?}); obs gap {obs_gap:e}, action gap {act_gap:.3}",
                        task.id,
                        ma.seed,
                        ma.step,
                        completed(&ma.truth),
                        ma.truth.pours,
                        ma.truth.presses,
                        ma.truth.hidden,
                        mb.seed,
                        mb.step,
                        completed(&mb.truth),
                        mb.truth.pours,
                        mb.truth.presses,
                        mb.truth.hidden,
                    ));
                }
            }
        }
    }
    None
}

#[test]
fn every_task_with_hidden_memory_state_has_an_aliasing_witness_on_expert_trajectories() {
    let mut missing = Vec::new();
    let mut unexpected = Vec::new();
    for task in registry() {
        let exempt = NO_WITNESS.iter().find(|(id, _)| *id == task.id);
        match (find_witness(&task), exempt) {
            (Some(w), None) => println!("{w}"),
            (None, Some((_, why))) => println!("{}: no witness ({why})", task.id),
            (None, None) => missing.push(task.id.clone()),
            (Some(w), Some(_)) => unexpected.push(w),
        }
    }
    assert!(missing.is_empty(), "no aliasing witness for {missing:?}");
    assert!(
        unexpected.is_empty(),
        "listed as having no witness, yet aliased (take them off NO_WITNESS): {unexpected:?}"
    );
    for (id, _) in NO_WITNESS {
        assert!(Task::by_id(id).is_some(), "{id} is not a registry task");
    }
}

#[test]
fn the_tasks_without_a_memory_stage_are_exactly_the_ones_without_a_witness() {
    // Reports flag a task `no_witness` when `first_memory_stage` names no stage: that must be
    // the list this file proves on expert trajectories, no more and no fewer.
    for task in registry() {
        let arena = Arena::new(&task, 0);
        let stage = hymes_arena::first_memory_stage(&task, arena.stages());
        let exempt = NO_WITNESS.iter().any(|(id, _)| *id == task.id);
        assert_eq!(
            stage.is_none(),
            exempt,
            "{}: memory stage {stage:?}",
            task.id
        );
    }
}

#[test]
fn larger_configurations_stay_aliased() {
    let pours = Task::by_id("count-sauce-cookies-drainer").map(|t| t.with_count(4));
    let presses = Task::by_id("real-button-count").map(|t| t.with_count(4));
    for task in [pours, presses].into_iter().flatten() {
        assert!(find_witness(&task).is_some(), "{}", task.id);
    }
}
