//! The built-in memory arena: an SO-101 tabletop simulator with 15 memory-dependent tasks.
//!
//! hymes must run its main job on a machine with no robot and no external simulator, and every
//! claim of the paper (memory as code fixes aliased decisions) must be measurable here. The
//! tasks need memory: the policy's observation does not reveal the task state at the decision
//! points (tests find aliasing witnesses on expert trajectories, for every task where
//! RoboMemArena's visibility leaves the state hidden; `tests/aliasing.rs` lists the others).
//!
//! - [`catalog`]: the items (objects and fixtures), each with a fixed observation slot;
//! - [`Physics`]: an episode's physical constants (button travel, the tilt that counts a pour, door
//!   travel, object sizes), nominal or varied +-30 % per episode (EVALUATION.md rule 1);
//! - `world`: the physics-lite rules (grasp, release, pour, press, rails) and the one visibility
//!   function (RoboMemArena's: plates and open containers show their contents, a shut microwave
//!   hides them, a cabinet hides them from the scene camera but not from the wrist camera above
//!   its opening);
//! - [`tasks`]: the registry of 15 tasks and their configurable parameters;
//! - [`Arena`]: one episode: `step`, the policy's observation, the camera view, the ground truth,
//!   stage progress, CSR, the goal predicate (TSR), `render`;
//! - [`ArenaSimulator`], [`ArenaEnvironment`], [`ArenaScorer`]: the arena behind hymes-env's
//!   `Simulator`, `Environment` and `Scorer` (what the loop drives);
//! - [`Expert`]: scripted privileged experts;
//! - [`first_memory_stage`]: where each task's first memory-dependent decision lies (reports
//!   tell a motor failure from a memory failure by it);
//! - [`demo`]: the on-disk demonstration format (JSON lines), its writer and reader.
//!
//! Units: metres, radians, seconds, in the robot base frame (x forward, y left, z up). Actions are
//! joint positions: the SO-101's five arm joints then the gripper jaw, radians (hymes-so101), sent
//! at [`CONTROL_HZ`] and velocity-limited per step.
//!
//! ```no_run
//! use hymes_arena::{ArenaSimulator, Task};
//! use hymes_env::{Perception, PerceptionConfig, SimulatedDetector, Simulator};
//! let task = Task::by_id("count-sauce-cookies-drainer").expect("registered");
//! let sim = ArenaSimulator::new(vec![task.clone()]);
//! let mut episode = sim.episode(&task.spec(), 0).expect("a registered task");
//! let mut detector = SimulatedDetector::new(PerceptionConfig::default(), 0);
//! let env = &mut episode.environment;
//! while !env.step_limit_reached() && !episode.scorer.goal_reached() {
//!     let _policy_input = env.policy_input(); // 128 f32
//!     let _percept = detector.perceive(env.step_index(), &env.camera()); // seen-once keypoints
//!     let row = episode.scorer.expert(1).expect("the arena has an expert");
//!     env.execute(&row);
//! }
//! assert!(episode.scorer.goal_reached());
//! ```
//!
//! Measured (`cargo bench -p hymes-arena --bench steps`, one core of the 2-core development
//! machine): about 7 million simulator steps/s (`step/*`), about 4 million with both observations
//! built at every step (`step+observe/*`; measured when the second one was the program's
//! observation, now the camera view, not re-measured), a 224x224 frame in about 115 microseconds
//! (`render`).
//! The experts reach TSR 1.0 on all 15 tasks over the paper's episodes (`hymes expert --task all`).

mod arena;
pub mod catalog;
pub mod demo;
mod expert;
mod observation;
mod physics;
mod render;
mod setup;
mod sim;
mod stage;
pub mod tasks;
mod witness;
mod world;

pub use arena::{Arena, CONTROL_HZ};
pub use catalog::Item;
pub use expert::{EXPERT_NOISE_M, Expert, ExpertScore, run_expert, score_expert};
pub use observation::{
    GroundTruth, ItemTruth, POLICY_OBS_DIM, POLICY_OBS_LAYOUT, PolicyObservation, SLOT_DIM,
    policy_vector,
};
pub use physics::{Physics, VARIATION};
pub use render::{FRAME_SIZE, RenderError, RgbImage};
pub use setup::{CUE_STEPS, Cue};
pub use sim::{ArenaEnvironment, ArenaScorer, ArenaSimulator};
pub use stage::{Check, Stage};
pub use tasks::{Category, Task, TaskKind, registry, vocabulary_texts};
pub use witness::first_memory_stage;
