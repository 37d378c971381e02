//! # hymes-env: the loop's seams to the world
//!
//! The HyMeS loop meets the world in three places, kept apart so that nothing a robot could not
//! know reaches a program or a policy (the rules of `EVALUATION.md`, rule 1):
//!
//! | seam | who implements it | what crosses it |
//! |---|---|---|
//! | [`Environment`] | a simulator, a real arm, an external simulator behind a client | proprioception, the policy's observation, what the cameras show, action rows |
//! | [`Perception`] | [`SimulatedDetector`] for any environment; a real detector | keypoints, only of what a camera has seen |
//! | [`Scorer`] | simulators only | stage progress, the goal predicate, answers for a simulated VLM, a scripted expert |
//!
//! A [`Simulator`] starts one episode's environment and scorer for a task and seed. The loop
//! (hymes-loop) depends on these traits alone; the built-in arena (hymes-arena) implements them.
//! Programs and policies see the environment and perception; only reports see the scorer.

mod environment;
mod perception;
mod physics;
mod scorer;
mod task;

pub use environment::{ActionSpace, CameraView, Environment, Frame, Proprio, Sighting};
pub use perception::{
    DEFAULT_KEYPOINT_NOISE_M, Keypoint, Percept, Perception, PerceptionConfig, SimulatedDetector,
};
pub use physics::PhysicsVariation;
pub use scorer::{Scorer, VlmTruth};
pub use task::{EnvError, Simulator, SimulatorEpisode, TaskSpec};
