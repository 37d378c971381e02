//! EVALUATION.md rule 1 under the physics variation: a program whose threshold is a simulator
//! constant fails, one that reads its thresholds from its own sightings and a margin over the
//! whole varied range does not.
//!
//! Two tiny button programs drive the arm straight down over the button and back up, once per
//! press the card asks for, and count their own presses. `Copied` presses to just past the
//! simulator's nominal press depth (10 mm under the top) and lifts to just past its nominal
//! re-arming height (20 mm over it): the thresholds a program copied from the arena's source.
//! `Sighted` reads the button's top from the camera and pushes 16 mm under it (past the deepest
//! a varied button needs, 13 mm) and lifts 30 mm over it (past the highest re-arm, 26 mm): it
//! knows only that buttons of this kind are within +-30 % of their specification. Both think
//! they pressed the right number of times; the arena counts what the button registered.

use hymes_arena::{Arena, Physics, Task};
use hymes_so101::{Action, HOME_RAD, IkOptions, ik};
use nalgebra::Vector3;

#[derive(Debug, Clone, Copy)]
struct Judge {
    /// How far under the button's sighted top a push goes before the program counts it.
    depth_m: f64,
    /// How far over the top the fingertip lifts between pushes.
    lift_m: f64,
}

const COPIED: Judge = Judge {
    depth_m: 0.0105,
    lift_m: 0.0205,
};
const SIGHTED: Judge = Judge {
    depth_m: 0.016,
    lift_m: 0.03,
};

/// Step the arena toward the joints that put the TCP at `p` until it is there.
fn go(arena: &mut Arena, p: Vector3<f64>) {
    let seed = arena.joints();
    let sol = ik(
        &p,
        &[seed[0], seed[1], seed[2], seed[3], seed[4]],
        &IkOptions {
            approach: None,
            ..IkOptions::default()
        },
    );
    assert!(sol.converged, "{p:?}");
    let q = sol.joints_rad;
    let target: Action = [q[0], q[1], q[2], q[3], q[4], seed[5]];
    for _ in 0..120 {
        arena.step(&target);
    }
}

/// Press `n` times by `judge`'s thresholds, then back home; the presses the arena registered.
fn press(task: &Task, seed: u64, physics: Physics, judge: Judge) -> (u32, u32) {
    let mut arena = Arena::with_physics(task, seed, physics);
    let cue = arena.camera().text.expect("the card shows the count");
    let n: u32 = cue.parse().expect("a count");
    let top = arena
        .camera()
        .in_view
        .iter()
        .find(|s| s.name == "button")
        .map(|s| Vector3::from(s.position_m))
        .expect("the button is in view");
    let over = |dz: f64| top + Vector3::new(0.0, 0.0, dz);
    go(&mut arena, over(judge.lift_m));
    for _ in 0..n {
        go(&mut arena, over(-judge.depth_m));
        go(&mut arena, over(judge.lift_m));
    }
    let home = HOME_RAD;
    let mut q = arena.joints();
    q[..5].copy_from_slice(&home);
    for _ in 0..120 {
        arena.step(&q);
    }
    (n, arena.ground_truth().presses)
}

#[test]
fn a_threshold_copied_from_the_simulator_fails_under_variation_one_from_sightings_does_not() {
    let task = Task::by_id("real-button-count").expect("registered");
    let seeds = 20000..20016;
    let mut copied_failed = 0;
    for seed in seeds.clone() {
        // at the nominal constants the copied thresholds are right
        let (n, got) = press(&task, seed, Physics::nominal(), COPIED);
        assert_eq!(got, n, "seed {seed}: nominal physics, copied thresholds");
        let physics = Physics::varied(&task, seed);
        let (n, got) = press(&task, seed, physics.clone(), SIGHTED);
        assert_eq!(
            got, n,
            "seed {seed}: the sighted program's count under {physics:?}"
        );
        let (n, got) = press(&task, seed, physics, COPIED);
        if got != n {
            copied_failed += 1;
        }
    }
    eprintln!("copied thresholds failed {copied_failed} varied episodes");
    assert!(
        copied_failed >= 4,
        "the copied thresholds failed in only {copied_failed} of {} varied episodes",
        seeds.count()
    );
}
