//! hymes-policy: the frozen motor policy and how programs steer it.
//!
//! - [`constraint`]: the constraint R_t a program selects (reach, via-point, keep-above, avoid,
//!   gripper, weighted sums, a custom reward), with analytic gradients on the end-effector trajectory.
//! - [`adapter`]: action spaces (end-effector deltas, absolute end-effector positions, joint
//!   positions through forward kinematics) mapping a chunk to that trajectory and chaining the
//!   gradient back.
//! - [`field`]: the velocity-field trait and the two time conventions of the field.
//! - [`sampler`]: the guided sampler (eq. 8), the adaptive schedule (eq. 9) and VLS's options.

pub mod adapter;
pub mod constraint;
pub mod field;
mod normalization;
pub mod sampler;
mod trajectory;

#[cfg(test)]
mod testing;

pub use adapter::{
    ActionAdapter, ChunkView, EeAbsolute, EeDelta, GripperChannel, JointPositions, Kinematics, Real,
};
pub use constraint::{
    Constraint, ConstraintError, CustomReward, GripperState, RewardProvider, Steps, Term, TermKind,
};
pub use field::{FieldError, TimeConvention, VelocityField};
pub use normalization::Normalization;
pub use sampler::{
    AdaptiveSchedule, Episode, Guidance, GuidanceOptions, GuidedSampler, Objective, Sample,
    SampleError, ScheduleState,
};
pub use trajectory::{RewardValue, Trajectory, TrajectoryGrad};
