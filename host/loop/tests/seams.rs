//! The loop runs any world behind the seams, not only the arena: a toy simulator (a cup that
//! comes into view at step 6, a goal the scorer alone decides) driven end to end.

use std::cell::RefCell;
use std::rc::Rc;

use hymes_loop::record::Mode;
use hymes_loop::{
    ActionSpace, Actor, CameraView, EnvError, Environment, LoopConfig, RunSetup, Scorer, Simulator,
    SimulatorEpisode, TaskSpec, VlmTruth, jobs, run,
};

/// A still arm; a cup in view from step `CUP_AT`; the goal holds once the arm has held still for
/// `GOAL_AT` steps.
const CUP_AT: u32 = 6;
const GOAL_AT: u32 = 21;

#[derive(Debug, Default)]
struct Toy {
    step: u32,
    joints: [f64; 6],
}

struct ToyEnv(Rc<RefCell<Toy>>);
struct ToyScorer(Rc<RefCell<Toy>>);

impl Environment for ToyEnv {
    fn action_space(&self) -> ActionSpace {
        ActionSpace::So101JointPositions
    }
    fn step_index(&self) -> u32 {
        self.0.borrow().step
    }
    fn time_s(&self) -> f64 {
        f64::from(self.0.borrow().step) / 30.0
    }
    fn step_limit_reached(&self) -> bool {
        self.0.borrow().step >= 200
    }
    fn proprio(&self) -> hymes_env::Proprio {
        let t = self.0.borrow();
        hymes_env::Proprio {
            joints_rad: t.joints[..5].to_vec(),
            ee_position_m: [0.2, 0.0, 0.1],
            gripper: 1.0,
        }
    }
    fn hold(&self) -> Vec<f64> {
        self.0.borrow().joints.to_vec()
    }
    fn policy_input(&self) -> Vec<f32> {
        vec![0.0; 128]
    }
    fn camera(&self) -> CameraView {
        let step = self.0.borrow().step;
        CameraView {
            in_view: (step >= CUP_AT)
                .then(|| hymes_env::Sighting {
                    name: "cup".into(),
                    position_m: [0.25, 0.05, 0.03],
                })
                .into_iter()
                .collect(),
            text: None,
        }
    }
    fn frame_png(&self) -> Option<Vec<u8>> {
        None
    }
    fn execute(&mut self, row: &[f64]) {
        let mut t = self.0.borrow_mut();
        t.joints.copy_from_slice(&row[..6]);
        t.step += 1;
    }
}

impl Scorer for ToyScorer {
    fn stages(&self) -> Vec<(String, bool)> {
        vec![("wait".into(), self.goal_reached())]
    }
    fn csr(&self) -> f64 {
        if self.goal_reached() { 1.0 } else { 0.0 }
    }
    fn goal_reached(&self) -> bool {
        self.0.borrow().step >= GOAL_AT
    }
    fn vlm_truth(&self, _stage: &str) -> VlmTruth {
        VlmTruth::Unknown
    }
    fn expert(&mut self, rows: usize) -> Option<Vec<f64>> {
        let hold = self.0.borrow().joints;
        Some(hold.iter().copied().cycle().take(rows * 6).collect())
    }
}

struct ToySimulator;

impl Simulator for ToySimulator {
    fn episode(&self, task: &TaskSpec, _seed: u64) -> Result<SimulatorEpisode, EnvError> {
        if task.id != "toy" {
            return Err(EnvError::UnknownTask(task.id.clone()));
        }
        let toy = Rc::new(RefCell::new(Toy::default()));
        Ok(SimulatorEpisode {
            environment: Box::new(ToyEnv(toy.clone())),
            scorer: Box::new(ToyScorer(toy)),
        })
    }
}

fn toy(id: &str) -> TaskSpec {
    TaskSpec {
        id: id.into(),
        category: "toy".into(),
        instruction: "wait for the cup".into(),
        episodes: 2,
        step_limit: 200,
    }
}

#[test]
fn the_loop_runs_a_world_it_has_never_heard_of() {
    let config = LoopConfig {
        record_steps: true,
        ..LoopConfig::default()
    };
    let policy_dir = hymes_policy::arena_policy_dir();
    let setup = RunSetup {
        simulator: &ToySimulator,
        policy_dir: &policy_dir,
        program: None,
        mode: Mode::Baseline,
        actor: Actor::Expert,
        config: &config,
    };
    let mut finished = Vec::new();
    let outcomes = run(setup, &jobs(&[toy("toy")], None, 0), |f| {
        finished.push(f.clone())
    })
    .expect("runs");
    assert_eq!(outcomes.len(), 2);
    for o in &outcomes {
        // The scorer's goal predicate ends the episode at the first control step past it.
        assert_eq!(o.ended, "goal");
        assert_eq!((o.tsr, o.csr), (1.0, 1.0));
        assert_eq!(o.arena_steps, 24, "six control steps of four rows");
    }
    for f in &finished {
        assert_eq!(f.meta.stages, ["wait"]);
        assert!(f.meta.first_observation.keypoints.is_empty());
        for s in &f.steps {
            // perception reports the cup only once the camera has shown it
            assert_eq!(
                s.observation.keypoints.len(),
                usize::from(s.arena_step >= CUP_AT),
                "step {}",
                s.arena_step
            );
        }
    }
}

#[test]
fn a_task_the_simulator_does_not_know_is_a_clear_error() {
    let config = LoopConfig::default();
    let policy_dir = hymes_policy::arena_policy_dir();
    let setup = RunSetup {
        simulator: &ToySimulator,
        policy_dir: &policy_dir,
        program: None,
        mode: Mode::Baseline,
        actor: Actor::Expert,
        config: &config,
    };
    let Err(err) = run(setup, &jobs(&[toy("nope")], Some(1), 0), |_| {}) else {
        panic!("an unknown task ran");
    };
    let text = err.to_string();
    assert!(
        text.contains("nope") && text.contains("unknown task"),
        "{text}"
    );
}
