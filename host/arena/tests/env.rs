//! The arena behind hymes-env's seams: what perception may know, the goal predicates, the
//! simulated VLM's ground truth, and the expert through `Scorer::expert`.

use std::collections::HashMap;

use hymes_arena::{
    ArenaEnvironment, ArenaScorer, ArenaSimulator, Item, POLICY_OBS_LAYOUT, SLOT_DIM, Task,
    registry,
};
use hymes_env::{
    Environment, Perception, PerceptionConfig, Scorer, SimulatedDetector, Simulator, VlmTruth,
};

fn start(task: &Task, seed: u64) -> (ArenaEnvironment, ArenaScorer) {
    ArenaSimulator::new(vec![task.clone()])
        .start(&task.spec(), seed)
        .expect("a task the simulator holds")
}

/// Execute `rows` (flattened, six numbers each).
fn execute(env: &mut ArenaEnvironment, rows: &[f64]) {
    for row in rows.chunks(6) {
        env.execute(row);
    }
}

/// Run the expert in chunks of `chunk` rows until the goal holds (plus `settle` more chunks) or
/// the step limit; every executed row, flattened.
fn run_expert(
    env: &mut ArenaEnvironment,
    scorer: &mut ArenaScorer,
    chunk: usize,
    settle: usize,
) -> Vec<f64> {
    let mut all = Vec::new();
    let mut left = settle;
    while !env.step_limit_reached() {
        if scorer.goal_reached() {
            if left == 0 {
                break;
            }
            left -= 1;
        }
        let rows = scorer.expert(chunk).expect("the arena has an expert");
        execute(env, &rows);
        all.extend(rows);
    }
    all
}

/// One episode of the perception check (see the test below); whether it checked a cabinet
/// search (an object hidden at the start came into view later).
fn perceive_episode(task: &Task, seed: u64, steps: u32) -> bool {
    let slots_at = POLICY_OBS_LAYOUT[3].1;
    let (mut env, mut scorer) = start(task, seed);
    let mut detector = SimulatedDetector::new(PerceptionConfig::default(), seed);
    let mut first_seen: HashMap<String, u32> = HashMap::new();
    let hidden_at_start: Vec<String> = scorer
        .ground_truth()
        .items
        .iter()
        .filter(|i| !i.visible)
        .map(|i| i.name.clone())
        .collect();
    while env.step_index() < steps && !env.step_limit_reached() {
        let step = env.step_index();
        let view = env.camera();
        // one visibility function: the camera shows exactly the policy's flagged slots
        let obs = env.policy_input();
        for item in Item::ALL {
            let at = slots_at + item.slot() * SLOT_DIM;
            let seen = view.in_view.iter().find(|s| s.name == item.name());
            assert_eq!(
                obs[at + 3] == 1.0,
                seen.is_some(),
                "{} seed {seed} step {step}: {} in the policy's view and the camera's",
                task.id,
                item.name()
            );
            if let Some(s) = seen {
                assert_eq!(obs[at], s.position_m[0] as f32);
            }
        }
        for s in &view.in_view {
            first_seen.entry(s.name.clone()).or_insert(step);
        }
        let percept = detector.perceive(step, &view);
        for k in &percept.keypoints {
            let first = first_seen.get(&k.name).copied();
            assert!(
                first.is_some_and(|f| f <= step),
                "{} seed {seed} step {step}: perception names {} (first in view {first:?})",
                task.id,
                k.name
            );
        }
        if step == 0 {
            for name in &hidden_at_start {
                assert!(
                    percept.keypoints.iter().all(|k| &k.name != name),
                    "{} seed {seed}: {name} starts hidden yet is reported",
                    task.id
                );
            }
        }
        let rows = scorer.expert(10).expect("the arena has an expert");
        execute(&mut env, &rows);
    }
    // the first search found what started hidden in a cabinet
    if task.id.contains("cabinet") || task.category.as_str() == "sequence" {
        let first = ["chocolate pudding", "butter", "cream cheese"]
            .into_iter()
            .find(|n| task.instruction.contains(n) && hidden_at_start.iter().any(|h| h == n));
        if let Some(name) = first {
            assert!(
                first_seen.get(name).is_some_and(|s| *s > 0),
                "{} seed {seed}: {name} never came into view",
                task.id
            );
            return true;
        }
    }
    false
}

#[test]
fn perception_names_an_item_only_after_the_camera_showed_it() {
    // 50 seeds of every task; episodes are cut at 200 steps, past the start and the first search
    // (the first object out of its cabinet and into the second, the cue, the first pours, the
    // microwave opened). Planning the 750 experts is most of the time: seeds are split over
    // threads.
    const STEPS: u32 = 200;
    const SEEDS: u64 = 50;
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get().clamp(2, 4)) as u64;
    let tasks = registry();
    let searched: usize = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|k| {
                let tasks = &tasks;
                s.spawn(move || {
                    let mut n = 0;
                    for task in tasks {
                        for seed in (k..SEEDS).step_by(threads as usize) {
                            n += usize::from(perceive_episode(task, seed, STEPS));
                        }
                    }
                    n
                })
            })
            .collect();
        workers
            .into_iter()
            .map(|w| w.join().expect("a perception worker panicked"))
            .sum()
    });
    assert_eq!(
        searched, 150,
        "cabinet searches checked (3 tasks x 50 seeds)"
    );
}

#[test]
fn the_expert_reaches_every_goal_through_the_simulator_seams() {
    let sim = ArenaSimulator::default();
    for task in registry() {
        for seed in 0..3 {
            let mut episode = sim.episode(&task.spec(), seed).expect("registered");
            assert!(
                !episode.scorer.goal_reached(),
                "{}: not done at the start",
                task.id
            );
            while !episode.environment.step_limit_reached() && !episode.scorer.goal_reached() {
                // chunks of 7 rows of which only 4 are executed: the expert must pick up where
                // the episode is
                let rows = episode.scorer.expert(7).expect("the arena has an expert");
                for row in rows.chunks(6).take(4) {
                    episode.environment.execute(row);
                }
            }
            assert!(
                episode.scorer.goal_reached(),
                "{} seed {seed}: {:?}",
                task.id,
                episode.scorer.stages()
            );
            assert_eq!(episode.scorer.csr(), 1.0, "{} seed {seed}", task.id);
        }
    }
    let unknown = hymes_env::TaskSpec {
        id: "no-such-task".into(),
        ..registry()[0].spec()
    };
    assert!(sim.episode(&unknown, 0).is_err());
}

#[test]
fn the_button_goal_is_exactly_n_presses_then_rest() {
    let base = Task::by_id("real-button-count").expect("registered");
    let (two, three) = (base.with_count(2), base.with_count(3));
    // the button's place does not depend on the count, so an arm scripted for three presses
    // presses three times in the two-press episode
    let (mut env, mut scorer) = start(&three, 0);
    let three_presses = run_expert(&mut env, &mut scorer, 10, 2);
    assert_eq!(scorer.ground_truth().presses, 3);

    let (mut env, scorer) = start(&two, 0);
    execute(&mut env, &three_presses);
    assert_eq!(scorer.ground_truth().presses, 3);
    assert_eq!(scorer.csr(), 1.0, "every ordered stage was passed");
    assert!(!scorer.goal_reached(), "one press too many, back at rest");

    let (mut env, mut scorer) = start(&two, 0);
    let mut exactly_n_away_from_rest = false;
    while !env.step_limit_reached() && !scorer.goal_reached() {
        if scorer.ground_truth().presses == 2 {
            exactly_n_away_from_rest = true;
            assert!(!scorer.goal_reached(), "two presses but not at rest");
        }
        let rows = scorer.expert(1).expect("the arena has an expert");
        execute(&mut env, &rows);
    }
    assert!(exactly_n_away_from_rest);
    assert!(scorer.goal_reached(), "two presses, then back at rest");
    assert_eq!(scorer.ground_truth().presses, 2);
    let tcp = env.proprio().ee_position_m;
    assert!(!env.step_limit_reached(), "it ended on the goal at {tcp:?}");
}

#[test]
fn vlm_truth_answers_only_what_a_camera_shows_now() {
    // an object inside a cabinet, seen from the scene camera (the arm at home)
    let task = Task::by_id("transfer-pudding-butter-cabinet").expect("registered");
    let (_env, scorer) = start(&task, 0);
    assert_eq!(scorer.vlm_truth("pick butter"), VlmTruth::Occluded);
    assert_eq!(scorer.vlm_truth("fly to the moon"), VlmTruth::Unknown);
    let (mut env, mut scorer) = start(&task, 0);
    run_expert(&mut env, &mut scorer, 10, 3);
    assert!(scorer.goal_reached());
    assert_eq!(
        scorer.vlm_truth("place butter in cabinet 2"),
        VlmTruth::Occluded,
        "done, but inside cabinet 2"
    );

    // on a plate: in view, done or not
    let task = Task::by_id("transfer-butter-cheese-plate").expect("registered");
    let (mut env, mut scorer) = start(&task, 0);
    assert_eq!(
        scorer.vlm_truth("pick butter"),
        VlmTruth::Visible { done: false }
    );
    run_expert(&mut env, &mut scorer, 10, 3);
    assert_eq!(
        scorer.vlm_truth("place butter in plate 2"),
        VlmTruth::Visible { done: true }
    );
    // the scene now, not the latched progress: the butter was picked, and is no longer held
    assert!(scorer.stages()[0].1, "pick butter is complete");
    assert_eq!(
        scorer.vlm_truth("pick butter"),
        VlmTruth::Visible { done: false }
    );

    // inside the microwave: in view while its door is open, occluded once it is shut
    let task = Task::by_id("occlusion-cookies-chocolate-microwave").expect("registered");
    let (mut env, mut scorer) = start(&task, 0);
    let mut seen_inside_open = false;
    while !env.step_limit_reached() && !scorer.goal_reached() {
        let stages = scorer.stages();
        if stages[2].1 && !stages[5].1 {
            seen_inside_open |=
                scorer.vlm_truth("place cookies in microwave") == VlmTruth::Visible { done: true };
        }
        let rows = scorer.expert(5).expect("the arena has an expert");
        execute(&mut env, &rows);
    }
    assert!(scorer.goal_reached());
    assert!(seen_inside_open, "the open microwave shows the cookies");
    assert_eq!(
        scorer.vlm_truth("place cookies in microwave"),
        VlmTruth::Occluded
    );
    assert_eq!(
        scorer.vlm_truth("close microwave"),
        VlmTruth::Visible { done: true }
    );
}

#[test]
fn vlm_truth_of_a_count_is_unseen_and_of_a_state_is_the_scene_now() {
    // Pour counts are history no frame shows: unseen before, during and after the pours. The
    // bottle's pick is a state of the scene: done exactly while it is held.
    let task = Task::by_id("count-sauce-cookies-drainer").expect("registered");
    let (mut env, mut scorer) = start(&task, 0);
    let names: Vec<String> = scorer.stages().into_iter().map(|(n, _)| n).collect();
    let pick = names
        .iter()
        .position(|n| n == "pick tomato sauce")
        .expect("a pick stage");
    assert!(names.iter().any(|n| n == "pour 2"), "{names:?}");
    let (mut held, mut not_held, mut after_two) = (0, 0, 0);
    // on to a few chunks past the goal: the bottle put down, its pick complete and not held
    let mut settle = 4;
    while !env.step_limit_reached() && settle > 0 {
        settle -= usize::from(scorer.goal_reached());
        for pour in ["pour 1", "pour 2"] {
            assert_eq!(scorer.vlm_truth(pour), VlmTruth::Unseen, "{pour}");
        }
        let holding = scorer.ground_truth().held.as_deref() == Some("tomato sauce");
        assert_eq!(
            scorer.vlm_truth("pick tomato sauce"),
            VlmTruth::Visible { done: holding }
        );
        assert_eq!(scorer.stages_now()[pick], holding);
        held += usize::from(holding);
        not_held += usize::from(!holding && scorer.stages()[pick].1);
        after_two += usize::from(scorer.ground_truth().pours["cookies"] >= 2);
        let rows = scorer.expert(5).expect("the arena has an expert");
        execute(&mut env, &rows);
    }
    assert!(scorer.goal_reached());
    assert!(
        held > 0 && not_held > 0 && after_two > 0,
        "{held} {not_held} {after_two}"
    );
    assert_eq!(
        scorer.vlm_truth("pour 2"),
        VlmTruth::Unseen,
        "two pours done"
    );

    // a press count likewise
    let task = Task::by_id("real-button-count").expect("registered");
    let (_env, scorer) = start(&task, 0);
    assert_eq!(scorer.vlm_truth("press 1"), VlmTruth::Unseen);
}

#[test]
fn the_environment_reports_proprio_and_renders() {
    let task = Task::by_id("real-observe-pick").expect("registered");
    let (mut env, _scorer) = start(&task, 0);
    let p = env.proprio();
    assert_eq!(p.joints_rad.len(), 5);
    assert_eq!(env.hold().len(), env.action_space().dim());
    assert!(env.camera().text.is_some(), "the cue card is shown");
    let png = env.frame_png().expect("a frame");
    assert_eq!(&png[1..4], b"PNG");
    let hold = env.hold();
    for _ in 0..hymes_arena::CUE_STEPS {
        env.execute(&hold);
    }
    assert_eq!(env.camera().text, None, "the card is gone");
    assert_eq!(env.hold(), hold, "holding keeps the arm still");
    assert!(env.policy_input().len() == hymes_arena::POLICY_OBS_DIM);
}
