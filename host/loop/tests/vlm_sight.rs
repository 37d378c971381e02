//! The simulated VLM over the arena answers from what the camera shows now (EVALUATION.md rule 5):
//! a question about history no frame shows (has the robot poured twice so far?) gets a
//! low-confidence guess whose "done" rate does not follow the truth, while a question about a state
//! of the scene (is the bottle held?) follows the scene now, through the error model.

use hymes_arena::{ArenaSimulator, Task};
use hymes_loop::{Environment, Scorer, SimulatedVlm, Vlm, VlmAnswer, VlmErrorModel, VlmQuery};

/// Per step of an expert episode of `task` (until a few steps past its goal): the truth of the
/// stages named `stages` now, and the simulated VLM's answer to each, asked every step.
fn ask_along(task: &Task, seed: u64, stages: &[&str]) -> Vec<Vec<(bool, VlmAnswer)>> {
    let (mut env, mut scorer) = ArenaSimulator::new(vec![task.clone()])
        .start(&task.spec(), seed)
        .expect("a task the simulator holds");
    let names: Vec<String> = scorer.stages().into_iter().map(|(n, _)| n).collect();
    let index: Vec<usize> = stages
        .iter()
        .map(|s| names.iter().position(|n| n == s).expect("a stage"))
        .collect();
    let model = VlmErrorModel {
        latency_steps: 0,
        ..VlmErrorModel::default()
    };
    let mut vlm = SimulatedVlm::new(model, seed);
    let mut out = Vec::new();
    let mut settle = 20;
    while !env.step_limit_reached() && settle > 0 {
        settle -= usize::from(scorer.goal_reached());
        let step = env.step_index();
        let now = scorer.stages_now();
        for (k, stage) in stages.iter().enumerate() {
            vlm.ask(VlmQuery {
                step,
                asked_at: step,
                stage: index[k] as u32,
                question: format!("{stage}?"),
                frames: Vec::new(),
                truth: scorer.vlm_truth(stage),
            });
        }
        let answers = vlm.poll(step);
        assert_eq!(answers.len(), stages.len());
        out.push(
            answers
                .into_iter()
                .zip(&index)
                .map(|(a, k)| (now[*k], a))
                .collect(),
        );
        let row = scorer.expert(1).expect("the arena has an expert");
        env.execute(&row);
    }
    out
}

/// The share of answers saying "done", their mean confidence, among those whose truth is `truth`.
fn done_rate(answers: &[&(bool, VlmAnswer)], truth: bool) -> (f64, f64, usize) {
    let some: Vec<&VlmAnswer> = answers
        .iter()
        .filter(|(t, _)| *t == truth)
        .map(|(_, a)| a)
        .collect();
    let n = some.len().max(1) as f64;
    (
        some.iter().filter(|a| a.done == Some(true)).count() as f64 / n,
        some.iter().map(|a| f64::from(a.confidence)).sum::<f64>() / n,
        some.len(),
    )
}

#[test]
fn the_vlm_guesses_about_unseen_history_and_answers_the_scene_now() {
    let task = Task::by_id("count-sauce-cookies-drainer").expect("registered");
    let (mut pours, mut picks) = (Vec::new(), Vec::new());
    for seed in 10_000..10_003 {
        for step in ask_along(&task, seed, &["pour 2", "pick tomato sauce"]) {
            let mut it = step.into_iter();
            pours.push(it.next().expect("pour 2"));
            picks.push(it.next().expect("pick"));
        }
    }
    let pours: Vec<&(bool, VlmAnswer)> = pours.iter().collect();
    let (before, conf_before, n_before) = done_rate(&pours, false);
    let (after, conf_after, n_after) = done_rate(&pours, true);
    assert!(n_before > 100 && n_after > 100, "{n_before} {n_after}");
    // after two pours as before them: guesses at the guess rate, of low confidence
    for (rate, confidence) in [(before, conf_before), (after, conf_after)] {
        assert!((rate - 0.2).abs() < 0.07, "done rate {rate}");
        assert!(confidence < 0.35, "confidence {confidence}");
    }
    assert!((after - before).abs() < 0.1, "{before} -> {after}");
    assert!(pours.iter().all(|(_, a)| a.note.contains("history")));

    // the bottle's pick: done while held, not once it is put down (the scene now)
    let picks: Vec<&(bool, VlmAnswer)> = picks.iter().collect();
    let (held, conf_held, n_held) = done_rate(&picks, true);
    let (free, conf_free, n_free) = done_rate(&picks, false);
    assert!(n_held > 100 && n_free > 100, "{n_held} {n_free}");
    assert!(held > 0.7 && free < 0.15, "held {held}, not held {free}");
    assert!(
        conf_held > 0.6 && conf_free > 0.6,
        "{conf_held} {conf_free}"
    );
}
