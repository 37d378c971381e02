//! Determinism gate: the same task, seed and actions give bit-identical trajectories; the expert
//! replays the same; different seeds give different layouts.

use hymes_arena::{Arena, Expert, Task, registry};

/// Every step's policy observation (as bits) and ground truth (as JSON) for an action sequence.
fn trajectory(task: &Task, seed: u64, actions: &[[f64; 6]]) -> (Vec<Vec<u32>>, Vec<String>) {
    let mut arena = Arena::new(task, seed);
    let mut obs = Vec::new();
    let mut truth = Vec::new();
    for a in actions {
        arena.step(a);
        obs.push(
            arena
                .policy_observation()
                .iter()
                .map(|v| v.to_bits())
                .collect(),
        );
        let mut t = serde_json::to_string(&arena.ground_truth()).expect("serialises");
        t.push_str(&serde_json::to_string(&arena.camera()).expect("serialises"));
        truth.push(t);
    }
    (obs, truth)
}

fn expert_actions(task: &Task, seed: u64) -> Vec<[f64; 6]> {
    let mut arena = Arena::new(task, seed);
    let mut expert = Expert::new(&arena);
    let mut actions = Vec::new();
    while !arena.is_done() && !expert.is_finished() {
        let a = expert.act(&arena);
        arena.step(&a);
        actions.push(a);
    }
    actions
}

#[test]
fn same_task_seed_and_actions_give_bit_identical_trajectories() {
    for task in registry() {
        let actions = expert_actions(&task, 3);
        assert_eq!(
            actions,
            expert_actions(&task, 3),
            "{}: the expert replays",
            task.id
        );
        let a = trajectory(&task, 3, &actions);
        let b = trajectory(&task, 3, &actions);
        assert!(a == b, "{}: trajectories differ", task.id);
    }
}

#[test]
fn seeds_change_the_layout() {
    let task = Task::by_id("transfer-pudding-butter-cabinet").expect("registered");
    let at =
        |seed| serde_json::to_string(&Arena::new(&task, seed).ground_truth()).expect("serialises");
    assert_ne!(at(0), at(1));
    assert_eq!(at(5), at(5));
}
