//! The arena behind the loop's seams (hymes-env): [`ArenaSimulator`] starts an episode, an
//! [`ArenaEnvironment`] is what the robot senses and does in it, an [`ArenaScorer`] its ground
//! truth. The two share the episode's one [`Arena`].
//!
//! | seam | arena side |
//! |---|---|
//! | `Environment::proprio` | the five arm joints, the TCP, the gripper opening; nothing else |
//! | `Environment::policy_input` | the 128-entry policy observation (the instruction goes to the policy as text) |
//! | `Environment::camera` | the items in view now at their true positions (`World::visible`), the cue card's text while shown |
//! | `Environment::execute` | one SO-101 joint-position row, velocity-limited |
//! | `Scorer::stages`, `csr`, `goal_reached` | the ordered stages, CSR, the goal predicate (TSR at the end) |
//! | `Scorer::stages_now` | each stage's check on the world now (the oracle-memory judge's truth) |
//! | `Scorer::vlm_truth` | [`Arena::vlm_truth`]: the stage's check on the scene now; `Occluded` while its item is out of view, `Unseen` for a count of pours or presses |
//! | `Scorer::expert` | the scripted [`Expert`]'s next rows, run on a copy of the episode |

use std::{cell::RefCell, rc::Rc};

use hymes_env::{
    ActionSpace, CameraView, EnvError, Environment, PhysicsVariation, Proprio, Scorer, Simulator,
    SimulatorEpisode, TaskSpec, VlmTruth,
};
use hymes_so101::Action;

use crate::{Arena, Expert, GroundTruth, Physics, Task};

impl Task {
    /// The task as the loop, reports and traces see it.
    pub fn spec(&self) -> TaskSpec {
        TaskSpec {
            id: self.id.clone(),
            category: self.category.as_str().to_string(),
            instruction: self.instruction.clone(),
            episodes: self.episodes,
            step_limit: self.step_limit,
        }
    }
}

/// Starts arena episodes for the tasks it holds, looked up by [`TaskSpec::id`], under its
/// physics variation ([`Physics::of`]: varied per episode unless built `with_physics(Nominal)`).
#[derive(Debug, Clone)]
pub struct ArenaSimulator {
    tasks: Vec<Task>,
    physics: PhysicsVariation,
}

impl ArenaSimulator {
    /// A simulator for these tasks (ids should be unique; the first of a repeated id is used),
    /// its physical constants varied per episode.
    pub fn new(tasks: Vec<Task>) -> Self {
        ArenaSimulator {
            tasks,
            physics: PhysicsVariation::Varied,
        }
    }

    /// The same simulator with its episodes' physics nominal or varied.
    pub fn with_physics(mut self, physics: PhysicsVariation) -> Self {
        self.physics = physics;
        self
    }

    /// Whether its episodes' physical constants are varied.
    pub fn physics(&self) -> PhysicsVariation {
        self.physics
    }

    /// The tasks it can run.
    pub fn tasks(&self) -> &[Task] {
        &self.tasks
    }

    /// The arena task with this id.
    pub fn task(&self, id: &str) -> Option<&Task> {
        self.tasks.iter().find(|t| t.id == id)
    }

    /// Lay out `task` for `seed`: the episode's environment and scorer, typed (what
    /// [`Simulator::episode`] boxes). The task's own instruction and step limit apply.
    pub fn start(
        &self,
        task: &TaskSpec,
        seed: u64,
    ) -> Result<(ArenaEnvironment, ArenaScorer), EnvError> {
        let t = self
            .task(&task.id)
            .ok_or_else(|| EnvError::UnknownTask(task.id.clone()))?;
        let physics = Physics::of(self.physics, t, seed);
        let arena = Rc::new(RefCell::new(Arena::with_physics(t, seed, physics)));
        Ok((
            ArenaEnvironment {
                arena: Rc::clone(&arena),
            },
            ArenaScorer {
                arena,
                expert: None,
                planned: Vec::new(),
            },
        ))
    }
}

impl Default for ArenaSimulator {
    /// The registry's 15 tasks, physics varied.
    fn default() -> Self {
        ArenaSimulator::new(crate::registry())
    }
}

impl Simulator for ArenaSimulator {
    fn episode(&self, task: &TaskSpec, seed: u64) -> Result<SimulatorEpisode, EnvError> {
        let (environment, scorer) = self.start(task, seed)?;
        Ok(SimulatorEpisode {
            environment: Box::new(environment),
            scorer: Box::new(scorer),
        })
    }
}

/// One arena episode as the robot meets it (no ground truth).
#[derive(Debug)]
pub struct ArenaEnvironment {
    arena: Rc<RefCell<Arena>>,
}

impl Environment for ArenaEnvironment {
    fn action_space(&self) -> ActionSpace {
        ActionSpace::So101JointPositions
    }

    fn step_index(&self) -> u32 {
        self.arena.borrow().step_index()
    }

    fn time_s(&self) -> f64 {
        self.arena.borrow().time_s()
    }

    fn step_limit_reached(&self) -> bool {
        self.arena.borrow().is_done()
    }

    fn proprio(&self) -> Proprio {
        let a = self.arena.borrow();
        Proprio {
            joints_rad: a.joints()[..5].to_vec(),
            ee_position_m: a.tcp(),
            gripper: a.gripper(),
        }
    }

    fn hold(&self) -> Vec<f64> {
        self.arena.borrow().joints().to_vec()
    }

    fn policy_input(&self) -> Vec<f32> {
        self.arena.borrow().policy_observation().to_vec()
    }

    fn camera(&self) -> CameraView {
        self.arena.borrow().camera()
    }

    fn frame_png(&self) -> Option<Vec<u8>> {
        self.arena.borrow().render().to_png().ok()
    }

    fn frame_rgb(&self) -> Option<hymes_env::Frame> {
        let image = self.arena.borrow().render();
        Some(hymes_env::Frame {
            width: image.width,
            height: image.height,
            rgb: image.rgb,
        })
    }

    /// One row: five joints then the jaw, radians. Missing or non-finite entries hold their
    /// joint; past the step limit nothing executes.
    fn execute(&mut self, row: &[f64]) {
        let mut a = self.arena.borrow_mut();
        if a.is_done() {
            return;
        }
        let mut action: Action = a.joints();
        for (slot, v) in action.iter_mut().zip(row) {
            if v.is_finite() {
                *slot = *v;
            }
        }
        a.step(&action);
    }
}

/// Where the expert's last rows were to lead: after the arena reaches `step` at `joints` by
/// executing them, the expert carries on from `expert`.
#[derive(Debug, Clone)]
struct Planned {
    step: u32,
    joints: Action,
    expert: Expert,
}

/// One arena episode's ground truth (reports, the simulated VLM, the scripted expert).
#[derive(Debug)]
pub struct ArenaScorer {
    arena: Rc<RefCell<Arena>>,
    expert: Option<Expert>,
    planned: Vec<Planned>,
}

impl ArenaScorer {
    /// The full ground truth now (reports and tests).
    pub fn ground_truth(&self) -> GroundTruth {
        self.arena.borrow().ground_truth()
    }
}

impl Scorer for ArenaScorer {
    fn stages(&self) -> Vec<(String, bool)> {
        let a = self.arena.borrow();
        a.stages()
            .iter()
            .zip(a.stage_progress())
            .map(|(s, done)| (s.name.clone(), done))
            .collect()
    }

    fn stages_now(&self) -> Vec<bool> {
        self.arena.borrow().stages_now()
    }

    fn csr(&self) -> f64 {
        self.arena.borrow().csr()
    }

    fn goal_reached(&self) -> bool {
        self.arena.borrow().goal_reached()
    }

    fn vlm_truth(&self, stage: &str) -> VlmTruth {
        self.arena.borrow().vlm_truth(stage)
    }

    fn memory_stage(&self) -> Option<usize> {
        let a = self.arena.borrow();
        crate::first_memory_stage(a.task(), a.stages())
    }

    /// The expert is planned on the first call, from the episode as it is then. Each call runs it
    /// on a copy of the episode; when the episode has since followed some of those rows (same
    /// step, same joints), the expert carries on from there, otherwise from where it was.
    fn expert(&mut self, rows: usize) -> Option<Vec<f64>> {
        let arena = self.arena.borrow();
        let expert = match self.expert.take() {
            None => Expert::new(&arena),
            Some(e) => self
                .planned
                .iter()
                .find(|p| p.step == arena.step_index() && p.joints == arena.joints())
                .map_or(e, |p| p.expert.clone()),
        };
        self.planned.clear();
        let mut copy = arena.clone();
        let mut out = Vec::with_capacity(rows * 6);
        let mut runner = expert.clone();
        for _ in 0..rows {
            if copy.is_done() {
                break;
            }
            let a = runner.act(&copy);
            copy.step(&a);
            out.extend_from_slice(&a);
            self.planned.push(Planned {
                step: copy.step_index(),
                joints: copy.joints(),
                expert: runner.clone(),
            });
        }
        self.expert = Some(expert);
        Some(out)
    }
}
