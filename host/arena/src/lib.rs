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
//! joint positions: the SO-101's five arm joints then the gripper jaw, radians (hymes-so101).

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
