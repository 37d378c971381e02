//! The built-in memory arena: an SO-101 tabletop simulator with 15 memory-dependent tasks.
//!
//! hymes must run its main job on a machine with no robot and no external simulator, and every
//! claim of the paper (memory as code fixes aliased decisions) must be measurable here. So the
//! tasks are built to need memory: the policy's observation does not reveal the task state at the
//! decision points (tests find aliasing witnesses on expert trajectories for every task).
//!
//! - [`catalog`]: the items (objects and fixtures), each with a fixed observation slot;
//! - `world`: the physics-lite rules (grasp, release, pour, press, rails, visibility);
//! - [`tasks`]: the registry of 15 tasks and their configurable parameters;
//! - [`Arena`]: one episode: `step`, the three views, stage progress, CSR and TSR, `render`;
//! - [`Expert`]: scripted privileged experts;
//! - [`demo`]: the on-disk demonstration format (JSON lines), its writer and reader.
//!
//! Units: metres, radians, seconds, in the robot base frame (x forward, y left, z up). Actions are
//! joint positions: the SO-101's five arm joints then the gripper jaw, radians (hymes-so101), sent
//! at [`CONTROL_HZ`] and velocity-limited per step.
//!
//! ```no_run
//! use hymes_arena::{Arena, Expert, Task};
//! let task = Task::by_id("count-sauce-cookies-drainer").expect("registered");
//! let mut arena = Arena::new(&task, 0);
//! let mut expert = Expert::new(&arena);
//! while !arena.is_done() && !expert.is_finished() {
//!     let _policy_input = arena.policy_observation(); // [f32; POLICY_OBS_DIM]
//!     let _program_input = arena.program_observation(); // maps onto the WIT observation
//!     let action = expert.act(&arena);
//!     arena.step(&action);
//! }
//! assert!(arena.goal_reached());
//! ```
//!
//! Measured (`cargo bench -p hymes-arena --bench steps`, one core of the 2-core development
//! machine): about 7 million simulator steps/s (`step/*`), about 4 million with both observations
//! built at every step (`step+observe/*`), a 224x224 frame in about 115 microseconds (`render`).
//! The experts reach TSR 1.0 on all 15 tasks over the paper's episodes (`hymes expert --task all`).

mod arena;
pub mod catalog;
pub mod demo;
mod expert;
mod observation;
mod render;
mod setup;
mod stage;
pub mod tasks;
mod world;

pub use arena::{Arena, CONTROL_HZ};
pub use catalog::Item;
pub use expert::{EXPERT_NOISE_M, Expert, ExpertScore, run_expert, score_expert};
pub use observation::{
    GroundTruth, INSTRUCTION_DIM, ItemTruth, Keypoint, POLICY_OBS_DIM, POLICY_OBS_LAYOUT,
    PolicyObservation, ProgramObservation, Proprio, SLOT_DIM, instruction_embedding,
};
pub use render::{FRAME_SIZE, RenderError, RgbImage};
pub use setup::{CUE_STEPS, Cue};
pub use stage::{Check, Stage};
pub use tasks::{Category, Task, TaskKind, registry};
