//! hymes-policy: the frozen motor policy and how programs steer it.
//!
//! - [`constraint`]: the constraint R_t a program selects (reach, via-point, keep-above, avoid,
//!   gripper, weighted sums, a custom reward), with analytic gradients on the end-effector trajectory.
//! - [`adapter`]: action spaces (end-effector deltas, absolute end-effector positions, joint
//!   positions through forward kinematics) mapping a chunk to that trajectory and chaining the
//!   gradient back.
//! - [`field`]: the velocity-field trait and the two time conventions of the field.
//! - [`language`]: the word tokenizer and vocabulary of a language-conditioned policy.
//! - [`motor`]: the loop's policy seam ([`MotorPolicy`]: condition on an observation, then
//!   integrate as a field), the local ONNX policy as one, [`PolicySource`] for `--policy`.
//! - [`sampler`]: the guided sampler (eq. 8), the adaptive schedule (eq. 9) and VLS's options.
//! - [`policy`]: the policy folder (`policy.toml` + ONNX graphs, see POLICY_FORMAT.md) and its
//!   inference through ONNX Runtime (`ort`, loaded dynamically).
//! - [`envelope`]: the safety envelope every chunk passes before a robot sees it.
//! - [`so101`]: the SO-101 joint-position action space (hymes-so101's kinematics).
//! - [`train`](mod@train): flow-matching training with candle (eq. 2) and ONNX export of the result.
//! - [`toy`]: the bimodal toy demonstrations the steering tests and benchmarks use.
//!
//! ONNX Runtime 1.31 is loaded at run time (`ort` with `load-dynamic`): from `ORT_DYLIB_PATH`, or
//! from `target/onnxruntime`, where `scripts/setup-onnxruntime` installs the PyPI wheel's library
//! (looked up above the executable and the current directory). Tests that run graphs need it.
//! The committed arena policy is in `assets/arena-policy` (see its README.md).

pub mod adapter;
pub mod constraint;
pub mod envelope;
pub mod field;
pub mod language;
pub mod motor;
mod normalization;
pub mod policy;
mod rng;
pub mod sampler;
pub mod so101;
pub mod toy;
pub mod train;
mod trajectory;

#[cfg(test)]
mod testing;

pub use adapter::{
    ActionAdapter, ChunkView, EeAbsolute, EeDelta, GripperChannel, JointPositions, Kinematics,
    Linearized, Real,
};
pub use constraint::{
    Constraint, ConstraintError, CustomReward, GripperState, RewardProvider, Steps, Term, TermKind,
};
pub use envelope::{Enveloped, HoldReason, SafetyEnvelope, Verdict};
pub use field::{FieldError, TimeConvention, VelocityField};
pub use language::{Vocabulary, VocabularyError};
pub use motor::{
    CameraNeed, LocalPolicy, MotorPolicy, Needs, PolicyObservation, PolicySource, PolicySpec,
    RgbFrame,
};
pub use normalization::Normalization;
pub use policy::{Manifest, ManifestError, Policy, PolicyError, RuntimeError};
pub use rng::Rng;
pub use sampler::{
    AdaptiveSchedule, Episode, Guidance, GuidanceOptions, GuidedSampler, Objective,
    ObjectiveScratch, Sample, SampleError, ScheduleState,
};
pub use so101::{So101Kinematics, so101_adapter};
pub use train::{TrainConfig, Trained, train, write_policy};
pub use trajectory::{RewardValue, Trajectory, TrajectoryGrad};

/// The committed arena policy's folder (`assets/arena-policy` of this crate's source tree).
pub fn arena_policy_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/arena-policy")
}
