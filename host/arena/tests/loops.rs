//! The experts demonstrate a pour and a press as loops, not as motions there and back: a policy
//! that sees only the arm's pose learns one way on from every pose of a loop, where a motion
//! there and back gives the same pose two (host/arena/src/expert.rs). Checked on the tasks'
//! own configurations (two pours; the card's presses), over seeds: the pose where the arm tips
//! the bottle is apart from the one where it turns it back, and the way down to a press from the
//! way up.

use hymes_arena::{Arena, Expert, Task};

/// A step of an expert's episode: its observation and the action it took.
struct Step {
    obs: Vec<f32>,
    action: [f64; 6],
    holding: bool,
}

fn episode(task: &str, seed: u64) -> Vec<Step> {
    let task = Task::by_id(task).expect("registered");
    let mut arena = Arena::new(&task, seed);
    let mut expert = Expert::new(&arena);
    let mut steps = Vec::new();
    while !arena.is_done() && !expert.is_finished() {
        let action = expert.act(&arena);
        steps.push(Step {
            obs: arena.policy_observation().to_vec(),
            action,
            holding: arena.ground_truth().held.is_some(),
        });
        arena.step(&action);
    }
    steps
}

#[test]
fn a_pour_tips_the_bottle_higher_than_it_turns_it_back() {
    for task in ["count-sauce-cookies-drainer", "count-butter-pour-drainer"] {
        for seed in 0..6 {
            let steps = episode(task, seed);
            // The wrist roll at the grasp: a pour turns away from it and back.
            let grasp = steps
                .iter()
                .find(|s| s.holding)
                .map(|s| f64::from(s.obs[4]))
                .expect("the expert grasps the bottle");
            let (mut tipping, mut turning_back) = (Vec::new(), Vec::new());
            for s in steps.iter().filter(|s| s.holding) {
                let (roll, z) = (f64::from(s.obs[4]), f64::from(s.obs[8]));
                // Mid-turn only: both motions pass every roll between upright and tipped.
                if !(0.3..1.0).contains(&(roll - grasp).abs()) {
                    continue;
                }
                let turn = s.action[4] - roll;
                if turn.abs() < 1e-6 {
                    continue;
                }
                if (turn > 0.0) == (roll > grasp) {
                    tipping.push(z);
                } else {
                    turning_back.push(z);
                }
            }
            assert!(
                tipping.len() >= 4 && turning_back.len() >= 4,
                "{task} seed {seed}: {} tipping and {} turning-back steps mid-turn",
                tipping.len(),
                turning_back.len()
            );
            let lowest_tip = tipping.iter().copied().fold(f64::INFINITY, f64::min);
            let highest_back = turning_back
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
            assert!(
                lowest_tip - highest_back > 0.02,
                "{task} seed {seed}: the bottle tips as low as {lowest_tip:.3} m and turns back as \
                 high as {highest_back:.3} m: the same pose on both ways"
            );
        }
    }
}

#[test]
fn a_press_goes_down_one_side_of_the_button_and_up_the_other() {
    for seed in 0..6 {
        let steps = episode("real-button-count", seed);
        let low = steps
            .iter()
            .map(|s| f64::from(s.obs[8]))
            .fold(f64::INFINITY, f64::min);
        let (mut down, mut up) = (Vec::new(), Vec::new());
        for pair in steps.windows(2) {
            let (a, b) = (&pair[0], &pair[1]);
            let (z, dz) = (f64::from(a.obs[8]), f64::from(b.obs[8] - a.obs[8]));
            // Within the press's last 3 cm above its lowest point, moving vertically.
            if z > low + 0.03 || dz.abs() < 1e-4 {
                continue;
            }
            let y = f64::from(a.obs[7]);
            if dz < 0.0 { down.push(y) } else { up.push(y) }
        }
        assert!(
            !down.is_empty() && !up.is_empty(),
            "seed {seed}: {} steps down and {} up near the button",
            down.len(),
            up.len()
        );
        let (down_max, down_min) = (
            down.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            down.iter().copied().fold(f64::INFINITY, f64::min),
        );
        let (up_max, up_min) = (
            up.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            up.iter().copied().fold(f64::INFINITY, f64::min),
        );
        let apart = (up_min - down_max).max(down_min - up_max);
        assert!(
            apart > 0.005,
            "seed {seed}: the way down (y {down_min:.3}..{down_max:.3}) and the way up (y \
             {up_min:.3}..{up_max:.3}) are not apart"
        );
    }
}
