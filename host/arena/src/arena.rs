//! One episode of one task: the simulator loop, what the robot senses, and the ground truth.
//!
//! What a program or a policy may read (the environment's side): [`Arena::joints`], the policy's
//! observation, [`Arena::camera`] (the items in view now and the cue card's text while shown),
//! [`Arena::render`]. What only reports read (the scorer's side): [`Arena::ground_truth`], the
//! stages, CSR, the goal, [`Arena::vlm_truth`]. Both sides use the one visibility function
//! (`World::visible`).

use hymes_env::{CameraView, Sighting, VlmTruth};
use hymes_so101::{Action, GRIPPER_JAW_LIMITS_RAD};

use crate::{
    catalog::{Item, Kind},
    observation::{
        CUE_AT, GroundTruth, ItemTruth, POLICY_OBS_DIM, PolicyObservation, SLOT_DIM, SLOTS_AT,
    },
    physics::Physics,
    setup::{CUE_STEPS, Cue, Setup},
    stage::{Progress, Stage},
    tasks::Task,
    world::{Support, World},
};

/// Control rate of the arena, Hz (LeRobot's SO-101 runs at 30 fps).
pub const CONTROL_HZ: f64 = 30.0;

/// An episode: `Arena::new(task, seed)`, then `step` until `is_done` (or the caller's own end).
#[derive(Debug, Clone)]
pub struct Arena {
    task: Task,
    seed: u64,
    setup: Setup,
    world: World,
    progress: Progress,
    step: u32,
}

impl Arena {
    /// Lay out `task` for `seed` at the nominal physical constants; the arm starts at home with
    /// the gripper open.
    pub fn new(task: &Task, seed: u64) -> Self {
        Self::with_physics(task, seed, Physics::nominal())
    }

    /// Lay out `task` for `seed` under `physics` (see [`Physics::of`]): the same layout as
    /// [`Arena::new`], with the episode's sizes, travels and thresholds.
    pub fn with_physics(task: &Task, seed: u64, physics: Physics) -> Self {
        let setup = Setup::new(task, seed, &physics);
        let mut world = World::with_physics(GRIPPER_JAW_LIMITS_RAD.1, physics);
        for (item, xy, container) in &setup.placements {
            world.place(*item, *xy, *container);
        }
        world.pour_targets = setup.pour_targets.clone();
        let progress = Progress::new(
            setup.stages.clone(),
            setup.goal.clone(),
            setup.goal_after_stages,
        );
        Self {
            task: task.clone(),
            seed,
            setup,
            world,
            progress,
            step: 0,
        }
    }

    /// Apply one joint-position action (five joints then the jaw, radians), velocity-limited.
    pub fn step(&mut self, action: &Action) {
        self.world.step(action);
        self.step += 1;
        if self.step >= CUE_STEPS {
            // the cue card is taken off the table
            self.world.present[Item::CueCard.slot()] = false;
        }
        self.progress.update(&self.world, self.step);
    }

    /// Apply a chunk of actions in order.
    pub fn step_chunk(&mut self, actions: &[Action]) {
        for a in actions {
            self.step(a);
        }
    }

    pub fn task(&self) -> &Task {
        &self.task
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The episode's physical constants (privileged: the scorer's and the experts' side).
    pub fn physics(&self) -> &Physics {
        &self.world.physics
    }

    /// Control steps taken so far.
    pub fn step_index(&self) -> u32 {
        self.step
    }

    pub fn time_s(&self) -> f64 {
        f64::from(self.step) / CONTROL_HZ
    }

    /// Whether the step limit is reached.
    pub fn is_done(&self) -> bool {
        self.step >= self.task.step_limit
    }

    /// Current joint positions (the action space): five joints then the jaw, radians.
    pub fn joints(&self) -> Action {
        self.world.q
    }

    /// The tool centre point now, metres (base frame).
    pub fn tcp(&self) -> [f64; 3] {
        self.world.tcp.into()
    }

    /// The gripper opening now, 0..1 (0 closed).
    pub fn gripper(&self) -> f64 {
        self.world.opening
    }

    /// The cue on the table now, if any.
    pub fn cue(&self) -> Option<Cue> {
        self.setup.cue.filter(|_| self.step < CUE_STEPS)
    }

    /// Whether `item` is in view now (the one visibility function; see the `world` module).
    pub fn visible(&self, item: Item) -> bool {
        self.world.visible(item)
    }

    /// What the cameras show now: every item in view at its true position (perception adds the
    /// noise and the memory of what was seen), and the cue card's text while it is on the table.
    pub fn camera(&self) -> CameraView {
        CameraView {
            in_view: Item::ALL
                .into_iter()
                .filter(|i| self.world.visible(*i))
                .map(|item| Sighting::new(item.name(), self.world.pos[item.slot()].into()))
                .collect(),
            text: self.cue().map(Cue::text),
        }
    }

    /// The policy's Markovian observation (the instruction reaches the policy as text beside it).
    pub fn policy_observation(&self) -> PolicyObservation {
        let w = &self.world;
        let mut o = [0.0f32; POLICY_OBS_DIM];
        for (k, v) in w.q[..5].iter().enumerate() {
            o[k] = *v as f32;
        }
        o[5] = w.opening as f32;
        for k in 0..3 {
            o[6 + k] = w.tcp[k] as f32;
        }
        for item in Item::ALL {
            if w.visible(item) {
                let at = SLOTS_AT + item.slot() * SLOT_DIM;
                let p = w.pos[item.slot()];
                o[at..at + 4].copy_from_slice(&[p.x as f32, p.y as f32, p.z as f32, 1.0]);
            }
        }
        match self.cue() {
            Some(Cue::Colour(block)) => {
                let k = [Item::RedBlock, Item::GreenBlock, Item::BlueBlock]
                    .iter()
                    .position(|b| *b == block);
                if let Some(k) = k {
                    o[CUE_AT + k] = 1.0;
                }
            }
            Some(Cue::Count(n)) if (1..=4).contains(&n) => o[CUE_AT + 2 + n as usize] = 1.0,
            _ => {}
        }
        o
    }

    /// The ground truth (stage checks, the simulated VLM, reports).
    pub fn ground_truth(&self) -> GroundTruth {
        let w = &self.world;
        let items = Item::ALL
            .into_iter()
            .filter(|i| w.present[i.slot()])
            .map(|item| {
                let i = item.slot();
                let support = if !item.is_object() {
                    "fixture".to_string()
                } else {
                    match w.support[i] {
                        Support::Table => "table".into(),
                        Support::Held => "held".into(),
                        Support::In(c) => format!("in {}", c.name()),
                        Support::OnTop(c) => format!("on {}", c.name()),
                    }
                };
                ItemTruth {
                    name: item.name().into(),
                    position_m: w.pos[i].into(),
                    visible: self.world.visible(item),
                    support,
                    opening_m: matches!(w.kind(item), Kind::Handle { .. }).then_some(w.rail_m[i]),
                }
            })
            .collect();
        GroundTruth {
            step: self.step,
            items,
            held: w.held.map(|h| h.name().to_string()),
            pours: w
                .pour_targets
                .iter()
                .map(|t| (t.name().to_string(), w.pours[t.slot()]))
                .collect(),
            presses: w.presses,
            cue: self.setup.cue.map(Cue::text),
            stages: self
                .stages()
                .iter()
                .zip(self.stage_progress())
                .map(|(s, d)| (s.name.clone(), d))
                .collect(),
            goal_reached: self.goal_reached(),
            hidden: self.setup.hidden.clone(),
        }
    }

    /// The task's ordered stages for this episode.
    pub fn stages(&self) -> &[Stage] {
        &self.progress.stages
    }

    /// The first stage not yet completed (`None` once every stage is).
    pub fn active_stage(&self) -> Option<&Stage> {
        self.progress.stages.get(self.progress.completed())
    }

    /// Per stage, in order: completed yet.
    pub fn stage_progress(&self) -> Vec<bool> {
        (0..self.progress.stages.len())
            .map(|k| k < self.progress.completed())
            .collect()
    }

    /// Per stage, in order: its check holds on the world now (not latched: a block picked and
    /// dropped again is complete but not held).
    pub fn stages_now(&self) -> Vec<bool> {
        self.progress
            .stages
            .iter()
            .map(|s| s.check.holds(&self.world))
            .collect()
    }

    /// Cumulative success rate of this episode: completed stages / stages, 0..1.
    pub fn csr(&self) -> f64 {
        self.progress.csr()
    }

    /// Whether the task's goal predicate holds now (a finished task; TSR is this at the end).
    pub fn goal_reached(&self) -> bool {
        self.progress.goal_reached(&self.world)
    }

    /// What a judge looking at the camera now could tell about the stage named `stage`, from the
    /// scene now (EVALUATION.md rule 5): `Unseen` for a check on history (pour or press counts:
    /// no frame shows how many so far), `Occluded` while the item a state check is about is out of
    /// view, else `Visible` with whether the check holds now (not the latched, ordered progress:
    /// a block picked and dropped again is not held); `Unknown` for a name that is not one of this
    /// episode's stages.
    pub fn vlm_truth(&self, stage: &str) -> VlmTruth {
        let Some(stage) = self.progress.stages.iter().find(|s| s.name == stage) else {
            return VlmTruth::Unknown;
        };
        let check = &stage.check;
        if check.is_history() {
            return VlmTruth::Unseen;
        }
        match check.subject() {
            Some(item) if !self.world.visible(item) => VlmTruth::Occluded,
            _ => VlmTruth::Visible {
                done: check.holds(&self.world),
            },
        }
    }

    /// Task success of this episode as 0 or 1 (averaged over episodes it is the TSR).
    pub fn tsr(&self) -> f64 {
        if self.goal_reached() { 1.0 } else { 0.0 }
    }

    pub(crate) fn world(&self) -> &World {
        &self.world
    }

    pub(crate) fn setup(&self) -> &Setup {
        &self.setup
    }

    /// Tests: an arena whose privileged plan data (not its world) is altered, to build experts that
    /// remember wrongly.
    #[cfg(test)]
    pub(crate) fn misremembered(&self, alter: impl FnOnce(&mut Task, &mut Setup)) -> Arena {
        let mut copy = self.clone();
        alter(&mut copy.task, &mut copy.setup);
        copy
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{
        expert::Expert,
        observation::{POLICY_OBS_LAYOUT, SLOTS_AT},
    };

    fn slot(o: &PolicyObservation, item: Item) -> [f32; 4] {
        let at = SLOTS_AT + item.slot() * SLOT_DIM;
        [o[at], o[at + 1], o[at + 2], o[at + 3]]
    }

    #[test]
    fn the_policy_sees_neither_hidden_objects_nor_a_removed_cue() {
        let task = Task::by_id("transfer-pudding-butter-cabinet").expect("registered");
        let arena = Arena::new(&task, 0);
        assert_eq!(
            arena.active_stage().map(|s| s.name.as_str()),
            Some("pick chocolate pudding")
        );
        let o = arena.policy_observation();
        assert_eq!(slot(&o, Item::Butter), [0.0; 4], "inside cabinet 1");
        assert_eq!(slot(&o, Item::Cabinet1)[3], 1.0);
        assert_eq!(slot(&o, Item::Popcorn), [0.0; 4], "not in this scene");
        let view = arena.camera();
        let names: Vec<&str> = view.in_view.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["cabinet 1", "cabinet 2"], "the camera agrees");

        let task = Task::by_id("real-observe-pick").expect("registered");
        let mut arena = Arena::new(&task, 0);
        assert!(arena.camera().text.is_some());
        let cue_at = POLICY_OBS_LAYOUT[4].1;
        assert_eq!(
            arena.policy_observation()[cue_at..cue_at + 7]
                .iter()
                .sum::<f32>(),
            1.0
        );
        let hold = arena.joints();
        for _ in 0..CUE_STEPS {
            arena.step(&hold);
        }
        assert_eq!(arena.camera().text, None);
        assert!(!arena.camera().in_view.iter().any(|s| s.name == "cue card"));
        assert!(
            arena.policy_observation()[cue_at..cue_at + 7]
                .iter()
                .all(|v| *v == 0.0)
        );
        assert_eq!(slot(&arena.policy_observation(), Item::CueCard), [0.0; 4]);
    }

    fn expert_actions(task: &Task, seed: u64) -> Vec<Action> {
        let mut arena = Arena::new(task, seed);
        let mut expert = Expert::new(&arena);
        let mut out = Vec::new();
        while !arena.is_done() && !expert.is_finished() {
            let a = expert.act(&arena);
            arena.step(&a);
            out.push(a);
        }
        out
    }

    #[test]
    fn pressing_too_often_completes_every_stage_but_fails_the_task() {
        let base = Task::by_id("real-button-count").expect("registered");
        let (two, three) = (base.with_count(2), base.with_count(3));
        let mut arena = Arena::new(&two, 0);
        arena.step_chunk(&expert_actions(&three, 0));
        assert_eq!(arena.ground_truth().presses, 3);
        assert_eq!(arena.csr(), 1.0);
        assert!(!arena.goal_reached());
        let mut exact = Arena::new(&two, 0);
        exact.step_chunk(&expert_actions(&two, 0));
        assert!(exact.goal_reached());
    }

    #[test]
    fn the_pouring_goal_is_exactly_n_pours_then_the_bottle_in_the_drainer() {
        let task = Task::by_id("count-sauce-cookies-drainer").expect("registered");
        // an expert that remembers one pour more than the task asks (same layout)
        let mut arena = Arena::new(&task, 0);
        let extra = arena.misremembered(|t, _| {
            if let crate::tasks::TaskKind::Pour { pours, .. } = &mut t.kind {
                *pours += 1;
            }
        });
        let mut expert = Expert::new(&extra);
        crate::expert::run_expert(&mut arena, &mut expert);
        assert_eq!(arena.ground_truth().pours["cookies"], 3);
        assert_eq!(arena.csr(), 1.0, "every ordered stage was passed");
        assert!(!arena.goal_reached(), "one pour too many");

        let mut arena = Arena::new(&task, 0);
        let mut expert = Expert::new(&arena);
        let mut poured_but_held = false;
        while !expert.is_finished() && !arena.is_done() {
            if arena.ground_truth().pours["cookies"] == 2
                && arena.world().held == Some(Item::TomatoSauce)
            {
                poured_but_held = true;
                assert!(!arena.goal_reached(), "the bottle is still held");
            }
            let a = expert.act(&arena);
            arena.step(&a);
        }
        assert!(poured_but_held);
        assert!(arena.goal_reached(), "two pours, the bottle in the drainer");
    }

    #[test]
    fn put_back_needs_the_trip_to_the_tray() {
        let task = Task::by_id("real-put-back").expect("registered");
        let mut arena = Arena::new(&task, 0);
        assert!(!arena.goal_reached(), "the block starts on its pad");
        arena.step_chunk(&expert_actions(&task, 0));
        assert!(arena.goal_reached());
    }

    #[test]
    fn the_policy_observation_does_not_count_pours() {
        let task = Task::by_id("count-sauce-cookies-drainer").expect("registered");
        let mut arena = Arena::new(&task, 0);
        let mut expert = Expert::new(&arena);
        let mut at_pose = Vec::new();
        while !expert.is_finished() {
            let a = expert.act(&arena);
            arena.step(&a);
            if arena.world().held == Some(Item::TomatoSauce)
                && (arena.joints()[4] - hymes_so101::HOME_RAD[4]).abs() < 1e-12
            {
                at_pose.push((
                    arena.ground_truth().pours["cookies"],
                    arena.policy_observation(),
                ));
            }
        }
        // The bottle upright again over the target after a pour (the demonstrated pour is a
        // loop that closes there): one more pour or the drainer follows, and nothing in view
        // says which.
        let one = at_pose.iter().find(|(n, _)| *n == 1).map(|(_, o)| o);
        let two = at_pose.iter().find(|(n, _)| *n == 2).map(|(_, o)| o);
        assert!(one.is_some() && two.is_some());
        let same = at_pose
            .iter()
            .any(|(n, o)| *n == 1 && at_pose.iter().any(|(m, p)| *m == 2 && o == p));
        assert!(
            same,
            "no pose after the first pour looks exactly like one after the second"
        );
    }

    #[test]
    fn stages_now_are_the_checks_on_the_world_not_the_latched_order() {
        let task = Task::by_id("real-put-back").expect("a task");
        let arena = Arena::new(&task, 3);
        // The block starts on its pad: the last stage's check (back on the pad) holds already,
        // but no stage is complete, since completion is in order.
        let now = arena.stages_now();
        assert_eq!(now, [false, false, false, true]);
        assert_eq!(arena.stage_progress(), [false; 4]);
    }
}
