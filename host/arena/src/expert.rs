//! Scripted experts: privileged controllers that solve every task from the ground truth.
//!
//! An expert plans its whole episode when it is built: a list of joint-space waypoints found by
//! damped-least-squares IK (the tool pointing down where the arm can, tilted outward higher up),
//! with small uniform noise on the transit waypoints above things (never on the grasp, release,
//! pour or press poses, nor on the home pose where the memory decisions are taken). At every step it
//! commands the next point on a straight joint-space line toward the current waypoint, within the
//! per-step velocity limit, so its actions are what a position-controlled SO-101 would be sent.

use hymes_so101::{
    Action, Approach, GRIPPER_JAW_LIMITS_RAD, HOME_RAD, IkOptions, Joints, MAX_ACTION_STEP_RAD, ik,
};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{
    arena::Arena,
    catalog::{Item, Kind},
    setup::CUE_STEPS,
    tasks::TaskKind,
};

const OPEN: f64 = GRIPPER_JAW_LIMITS_RAD.1;
const CLOSED: f64 = GRIPPER_JAW_LIMITS_RAD.0;
/// Wrist roll that tips a held bottle for a pour, radians (at least; see [`POUR_PAST_RAD`]).
const POUR_ROLL_RAD: f64 = 1.3;
/// The expert tips a bottle at least this far past the episode's pour tilt, radians.
const POUR_PAST_RAD: f64 = 0.2;
/// Height of the TCP over a pour target where the bottle turns back upright, metres (above the
/// target object's centre, or above the table for a fixture).
const POUR_LOW_M: f64 = 0.11;
/// The bottle tips this much higher than it turns back, metres.
const POUR_RISE_M: f64 = 0.03;
/// A press goes down this far to one side of the button's centre and comes up as far to the
/// other, metres (well inside the smallest button's radius).
const PRESS_SIDE_M: f64 = 0.006;
/// Default noise on transit waypoints, metres.
pub const EXPERT_NOISE_M: f64 = 0.004;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Op {
    Move(Action),
    Hold(u32),
    HoldUntilStep(u32),
}

/// A scripted expert for one episode.
#[derive(Debug, Clone)]
pub struct Expert {
    ops: Vec<Op>,
    cursor: usize,
    held_for: u32,
    ik_failures: usize,
}

struct Planner {
    ops: Vec<Op>,
    q: Action,
    rng: ChaCha8Rng,
    noise_m: f64,
    ik_failures: usize,
}

impl Planner {
    fn arm(&self) -> Joints {
        [self.q[0], self.q[1], self.q[2], self.q[3], self.q[4]]
    }

    fn push(&mut self, q: Action) -> Action {
        self.q = q;
        self.ops.push(Op::Move(q));
        q
    }

    fn with_arm(&self, arm: Joints) -> Action {
        [arm[0], arm[1], arm[2], arm[3], arm[4], self.q[5]]
    }

    /// Move the TCP to a point; `noisy` adds the transit noise.
    fn to(&mut self, p: Vector3<f64>, noisy: bool) -> Action {
        let q = self.solve(p, noisy);
        self.push(q)
    }

    /// The arm's pose (the jaw as it is) that puts the TCP at a point, found from the current
    /// pose; nothing is pushed. `noisy` adds the transit noise.
    fn solve(&mut self, p: Vector3<f64>, noisy: bool) -> Action {
        let mut p = p;
        if noisy && self.noise_m > 0.0 {
            let n = self.noise_m;
            p += Vector3::new(
                self.rng.random_range(-n..=n),
                self.rng.random_range(-n..=n),
                self.rng.random_range(-n..=n),
            );
        }
        let seed = self.arm();
        let approaches = [
            Approach::Down,
            Approach::Tilted {
                from_vertical_rad: 0.4,
            },
            Approach::Tilted {
                from_vertical_rad: 0.8,
            },
            Approach::Tilted {
                from_vertical_rad: 1.2,
            },
        ];
        let mut best = None;
        for approach in approaches {
            let sol = ik(
                &p,
                &seed,
                &IkOptions {
                    approach: Some(approach),
                    ..IkOptions::default()
                },
            );
            if sol.converged {
                best = Some(sol);
                break;
            }
            if best.is_none_or(|b: hymes_so101::IkSolution| sol.error_m < b.error_m) {
                best = Some(sol);
            }
        }
        let sol = best.unwrap_or_else(|| ik(&p, &seed, &IkOptions::default()));
        if !sol.converged {
            self.ik_failures += 1;
        }
        self.with_arm(sol.joints_rad)
    }

    fn jaw(&mut self, jaw: f64) {
        let mut q = self.q;
        q[5] = jaw;
        self.push(q);
    }

    fn home(&mut self) -> Action {
        let q = self.with_arm(HOME_RAD);
        self.push(q)
    }

    fn pick(&mut self, p: Vector3<f64>, clearance_m: f64) {
        if self.q[5] != OPEN {
            self.jaw(OPEN);
        }
        self.to(p + Vector3::new(0.0, 0.0, clearance_m), true);
        self.to(p, false);
        self.jaw(CLOSED);
        self.ops.push(Op::Hold(2));
        self.to(p + Vector3::new(0.0, 0.0, clearance_m), true);
    }

    /// Release a held object of half height `hh` over `xy`, the drop point `base_m` above the table.
    fn place(&mut self, xy: [f64; 2], base_m: f64, clearance_m: f64, hh: f64) {
        let drop = Vector3::new(xy[0], xy[1], base_m + hh + 0.012);
        self.to(drop + Vector3::new(0.0, 0.0, clearance_m), true);
        self.to(drop, false);
        self.jaw(OPEN);
        self.to(drop + Vector3::new(0.0, 0.0, clearance_m), true);
    }
}

fn floor_and_rim(c: Item) -> (f64, f64) {
    match c.kind() {
        Kind::Container { floor_m, rim_m, .. } => (floor_m, rim_m),
        _ => (0.0, 0.0),
    }
}

impl Expert {
    /// The expert for this episode, with the default transit noise seeded by the episode's seed.
    pub fn new(arena: &Arena) -> Self {
        Self::with_noise(arena, EXPERT_NOISE_M)
    }

    /// The expert with a given transit noise amplitude, metres (0 for none).
    pub fn with_noise(arena: &Arena, noise_m: f64) -> Self {
        let mut p = Planner {
            ops: Vec::new(),
            q: arena.joints(),
            rng: ChaCha8Rng::seed_from_u64(arena.seed() ^ 0x00e8_9e27),
            noise_m,
            ik_failures: 0,
        };
        let w = arena.world();
        let s = arena.setup();
        let pos = |i: Item| w.pos[i.slot()];
        // privileged: the episode's true sizes, travel and pour tilt
        let half_height = |i: Item| w.physics.half_height(i);
        match &arena.task().kind {
            TaskKind::Transfer { objects, to, .. } => {
                let (floor, rim) = floor_and_rim(*to);
                for (o, drop) in objects.iter().zip(&s.drops) {
                    p.pick(pos(*o), 0.07);
                    p.home();
                    p.place(*drop, floor, rim - floor + 0.03, half_height(*o));
                    p.home();
                }
            }
            TaskKind::Pour {
                first,
                bottle,
                target,
                pours,
                finally,
            } => {
                if let Some(f) = first {
                    let (floor, rim) = floor_and_rim(*target);
                    p.pick(pos(*f), 0.06);
                    let xy = [pos(*target).x - 0.015, pos(*target).y + 0.015];
                    p.place(xy, floor, rim - floor + 0.03, half_height(*f));
                }
                p.pick(pos(*bottle), 0.05);
                let t = pos(*target);
                let base = if target.is_object() { t.z } else { 0.0 };
                // A pour is a loop, not a back and forth: tip high, sink while tipped, turn
                // back low. Each point of it then has one way on, which a policy that sees only
                // the arm's pose can learn; only the low upright pose, where one more pour or
                // the drainer follows, is the count's decision (the task's memory).
                let low = Vector3::new(t.x, t.y, base + POUR_LOW_M);
                let high = p.to(low + Vector3::new(0.0, 0.0, POUR_RISE_M), false);
                let low = p.solve(low, false);
                let roll = POUR_ROLL_RAD.max(w.physics.pour_tilt_rad + POUR_PAST_RAD);
                let tipped = |mut q: Action| {
                    q[4] += roll;
                    q
                };
                for k in 0..*pours {
                    if k > 0 {
                        p.push(high);
                    }
                    p.push(tipped(high));
                    p.push(tipped(low));
                    p.ops.push(Op::Hold(4));
                    p.push(low);
                }
                let (floor, rim) = floor_and_rim(*finally);
                let c = pos(*finally);
                p.place([c.x, c.y], floor, rim - floor + 0.02, half_height(*bottle));
                p.home();
            }
            TaskKind::Microwave { first, second } => {
                let door = Item::MicrowaveDoor;
                let Kind::Handle { axis, travel_m } = w.kind(door) else {
                    unreachable!()
                };
                let axis = Vector3::from(axis);
                let shut = pos(door);
                let open = shut + axis * (travel_m + 0.01);
                let up = Vector3::new(0.0, 0.0, 0.05);
                p.to(shut + up, true);
                p.to(shut, false);
                p.jaw(CLOSED);
                p.to(open, false);
                p.jaw(OPEN);
                p.to(open + up, true);
                let (floor, rim) = floor_and_rim(Item::Microwave);
                let m = pos(Item::Microwave);
                p.pick(pos(*first), 0.06);
                p.place([m.x, m.y], floor, rim - floor + 0.03, half_height(*first));
                p.pick(pos(*second), 0.06);
                p.home();
                p.place(s.origin, 0.0, 0.05, half_height(*second));
                let opened = shut + axis * travel_m;
                p.to(opened + up, true);
                p.to(opened, false);
                p.jaw(CLOSED);
                p.to(shut - axis * 0.01, false);
                p.jaw(OPEN);
                p.to(shut + up, true);
                p.home();
            }
            TaskKind::ObservePick => {
                p.ops.push(Op::HoldUntilStep(CUE_STEPS));
                if let Some(target) = s.target {
                    p.pick(pos(target), 0.06);
                    p.to(pos(target) + Vector3::new(0.0, 0.0, 0.10), true);
                }
            }
            TaskKind::PressCount { .. } => {
                p.ops.push(Op::HoldUntilStep(CUE_STEPS));
                let n = s.stages.len();
                let b = pos(Item::Button);
                p.jaw(CLOSED);
                // A press is a loop too: down on one side of the button's centre, across, up on
                // the other; the count's decision is at the top of the way up.
                let side = Vector3::new(0.0, PRESS_SIDE_M, 0.0);
                let hover = p.to(b - side + Vector3::new(0.0, 0.0, 0.05), false);
                for k in 0..n {
                    if k > 0 {
                        p.push(hover);
                    }
                    p.to(b - side - Vector3::new(0.0, 0.0, 0.02), false);
                    p.to(b + side - Vector3::new(0.0, 0.0, 0.02), false);
                    p.to(b + side + Vector3::new(0.0, 0.0, 0.05), false);
                }
                p.home();
            }
            TaskKind::PutBack => {
                let block = Item::RedBlock;
                let hh = half_height(block);
                let (floor, rim) = floor_and_rim(Item::Tray);
                let tray = pos(Item::Tray);
                p.pick(pos(block), 0.06);
                p.home();
                p.place([tray.x, tray.y], floor, rim - floor + 0.04, hh);
                p.home();
                p.pick(Vector3::new(tray.x, tray.y, floor + hh), 0.06);
                p.home();
                p.place(s.origin, 0.0, 0.05, hh);
                p.home();
            }
        }
        Expert {
            ops: p.ops,
            cursor: 0,
            held_for: 0,
            ik_failures: p.ik_failures,
        }
    }

    /// Waypoints the IK could not reach within tolerance (0 for a sound layout).
    pub fn ik_failures(&self) -> usize {
        self.ik_failures
    }

    /// Whether the script has run to its end (the expert then holds still).
    pub fn is_finished(&self) -> bool {
        self.cursor >= self.ops.len()
    }

    /// The next action for the arena's current state.
    pub fn act(&mut self, arena: &Arena) -> Action {
        let current = arena.joints();
        while let Some(op) = self.ops.get(self.cursor) {
            match *op {
                Op::Move(target) => {
                    if current == target {
                        self.cursor += 1;
                        continue;
                    }
                    let mut scale: f64 = 1.0;
                    for i in 0..6 {
                        let d = (target[i] - current[i]).abs();
                        if d > MAX_ACTION_STEP_RAD[i] {
                            scale = scale.min(MAX_ACTION_STEP_RAD[i] / d);
                        }
                    }
                    if scale >= 1.0 {
                        return target;
                    }
                    let mut out = current;
                    for i in 0..6 {
                        out[i] = current[i] + (target[i] - current[i]) * scale;
                    }
                    return out;
                }
                Op::Hold(n) => {
                    if self.held_for < n {
                        self.held_for += 1;
                        return current;
                    }
                    self.held_for = 0;
                    self.cursor += 1;
                }
                Op::HoldUntilStep(step) => {
                    if arena.step_index() < step {
                        return current;
                    }
                    self.cursor += 1;
                }
            }
        }
        current
    }
}

/// Run the expert on one episode until it finishes (plus a few settling steps) or the step limit.
pub fn run_expert(arena: &mut Arena, expert: &mut Expert) {
    let mut settle = 3;
    while !arena.is_done() && settle > 0 {
        let a = expert.act(arena);
        arena.step(&a);
        if expert.is_finished() {
            settle -= 1;
        }
    }
}

/// Mean CSR and TSR of the expert over a task's evaluation episodes (seeds 0..episodes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpertScore {
    pub episodes: u32,
    pub csr: f64,
    pub tsr: f64,
}

/// Run the expert on every evaluation episode of `task`; `on_episode` is called after each.
pub fn score_expert(task: &crate::tasks::Task, mut on_episode: impl FnMut()) -> ExpertScore {
    let (mut csr, mut tsr) = (0.0, 0.0);
    for seed in 0..u64::from(task.episodes) {
        let mut arena = Arena::new(task, seed);
        let mut expert = Expert::new(&arena);
        run_expert(&mut arena, &mut expert);
        csr += arena.csr();
        tsr += arena.tsr();
        on_episode();
    }
    let n = f64::from(task.episodes.max(1));
    ExpertScore {
        episodes: task.episodes,
        csr: csr / n,
        tsr: tsr / n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::registry;

    /// Run an expert planned on a wrongly remembered copy of the episode on the real episode.
    fn misremembering(
        id: &str,
        alter: impl FnOnce(&mut crate::tasks::Task, &mut crate::setup::Setup),
    ) -> Arena {
        let task = crate::tasks::Task::by_id(id).expect("registered");
        let mut arena = Arena::new(&task, 1);
        let wrong = arena.misremembered(alter);
        let mut expert = Expert::new(&wrong);
        run_expert(&mut arena, &mut expert);
        arena
    }

    #[test]
    fn experts_that_remember_wrongly_fail_the_stage_checks() {
        let other = |xy: [f64; 2], choices: &[[f64; 2]]| {
            choices
                .iter()
                .copied()
                .find(|c| (c[0] - xy[0]).abs() + (c[1] - xy[1]).abs() > 0.01)
                .unwrap_or(xy)
        };
        let cases: Vec<(&str, Arena)> = vec![
            (
                "a transfer that redoes its first object",
                misremembering("transfer-pudding-butter-cabinet", |t, _| {
                    if let TaskKind::Transfer { objects, .. } = &mut t.kind {
                        objects[1] = objects[0];
                    }
                }),
            ),
            (
                "a sequence in the wrong order",
                misremembering("sequence-butter-popcorn-basket", |t, s| {
                    if let TaskKind::Transfer { objects, .. } = &mut t.kind {
                        objects.reverse();
                    }
                    s.drops.reverse();
                }),
            ),
            (
                "one pour too many",
                misremembering("count-sauce-cookies-drainer", |t, _| {
                    if let TaskKind::Pour { pours, .. } = &mut t.kind {
                        *pours += 1;
                    }
                }),
            ),
            (
                "one pour too few",
                misremembering("count-butter-pour-drainer", |t, _| {
                    if let TaskKind::Pour { pours, .. } = &mut t.kind {
                        *pours -= 1;
                    }
                }),
            ),
            (
                "the wrong original spot",
                misremembering("occlusion-cookies-chocolate-microwave", |_, s| {
                    s.origin = other(s.origin, &[[0.18, 0.06], [0.245, 0.06], [0.21, 0.13]]);
                }),
            ),
            (
                "the wrong colour",
                misremembering("real-observe-pick", |_, s| {
                    s.target = [Item::RedBlock, Item::GreenBlock, Item::BlueBlock]
                        .into_iter()
                        .find(|b| Some(*b) != s.target);
                }),
            ),
            (
                "the wrong pad",
                misremembering("real-put-back", |_, s| {
                    s.origin = other(s.origin, &[[0.18, 0.10], [0.19, 0.0], [0.18, -0.10]]);
                }),
            ),
        ];
        for (what, arena) in cases {
            assert!(
                !arena.goal_reached(),
                "{what}: {:?}",
                arena.ground_truth().stages
            );
        }
    }

    #[test]
    fn experts_solve_configurations_beyond_the_demonstrations() {
        let mut tasks = Vec::new();
        for id in [
            "count-sauce-cookies-drainer",
            "count-butter-pour-drainer",
            "real-button-count",
        ] {
            let task = crate::tasks::Task::by_id(id).expect("registered");
            tasks.extend([task.with_count(3), task.with_count(4)]);
        }
        for id in [
            "transfer-pudding-butter-cabinet",
            "sequence-butter-popcorn-basket",
        ] {
            let task = crate::tasks::Task::by_id(id).expect("registered");
            tasks.push(task.with_objects(&[
                Item::ChocolatePudding,
                Item::Butter,
                Item::CreamCheese,
            ]));
        }
        for task in tasks {
            for seed in 0..5 {
                let mut arena = Arena::new(&task, seed);
                let mut expert = Expert::new(&arena);
                run_expert(&mut arena, &mut expert);
                assert!(
                    arena.goal_reached(),
                    "{} seed {seed}: {:?}",
                    task.id,
                    arena.ground_truth().stages
                );
            }
        }
    }

    #[test]
    fn experts_solve_every_task_over_the_papers_episodes() {
        let mut report = Vec::new();
        for task in registry() {
            let mut success = 0;
            let mut csr = 0.0;
            let mut steps = 0;
            for seed in 0..u64::from(task.episodes) {
                let mut arena = Arena::new(&task, seed);
                let mut expert = Expert::new(&arena);
                assert_eq!(expert.ik_failures(), 0, "{} seed {seed}", task.id);
                run_expert(&mut arena, &mut expert);
                assert!(
                    expert.is_finished(),
                    "{} seed {seed}: ran out of steps at {:?}",
                    task.id,
                    arena.ground_truth()
                );
                success += usize::from(arena.goal_reached());
                csr += arena.csr();
                steps = steps.max(arena.step_index());
            }
            let tsr = success as f64 / f64::from(task.episodes);
            report.push(format!(
                "{}: tsr {tsr:.2} csr {:.2} max steps {steps}",
                task.id,
                csr / f64::from(task.episodes)
            ));
            if tsr < 0.95 {
                let mut arena = Arena::new(&task, 0);
                let mut expert = Expert::new(&arena);
                run_expert(&mut arena, &mut expert);
                report.push(format!("{:#?}", arena.ground_truth()));
            }
        }
        let text = report.join("\n");
        println!("{text}");
        assert!(!text.contains("{"), "{text}");
    }
}
