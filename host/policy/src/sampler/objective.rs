//! R and dR/dx on a model-space chunk: denormalise, map to the trajectory, evaluate the
//! constraint, chain back.

use crate::adapter::{ActionAdapter, ChunkView, Linearized};
use crate::constraint::{Constraint, ConstraintError, RewardProvider};
use crate::normalization::Normalization;
use crate::trajectory::TrajectoryGrad;

/// The active constraint in the policy's action space.
#[derive(Debug, Clone, Copy)]
pub struct Objective<'a> {
    pub constraint: &'a Constraint,
    pub adapter: &'a ActionAdapter,
    pub normalization: &'a Normalization,
}

/// Buffers one [`Objective`] evaluation fills and the next reuses (the sampler keeps one), so
/// that a guided integration step allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct ObjectiveScratch {
    actions: Vec<f64>,
    linearized: Linearized,
    grad: TrajectoryGrad,
}

impl Objective<'_> {
    /// R at the model-space chunk `x` (horizon x dim); the gradient dR/dx goes into `grad`.
    pub fn evaluate(
        &self,
        x: &[f32],
        horizon: usize,
        grad: &mut [f64],
        provider: Option<&mut dyn RewardProvider>,
    ) -> Result<f64, ConstraintError> {
        self.evaluate_with(x, horizon, grad, provider, &mut ObjectiveScratch::default())
    }

    /// [`evaluate`](Self::evaluate) reusing `scratch`'s buffers.
    pub fn evaluate_with(
        &self,
        x: &[f32],
        horizon: usize,
        grad: &mut [f64],
        provider: Option<&mut dyn RewardProvider>,
        scratch: &mut ObjectiveScratch,
    ) -> Result<f64, ConstraintError> {
        let dim = self.normalization.dim();
        self.normalization.denormalize_into(x, &mut scratch.actions);
        // Sizes are checked when the sampler is set up; a mismatch here is a bug, not bad input.
        let chunk = ChunkView {
            values: &scratch.actions[..],
            horizon,
            dim,
        };
        // One pass of the kinematics gives the trajectory and the Jacobians the pull-back needs.
        self.adapter.linearize(chunk, &mut scratch.linearized);
        let value = self.constraint.evaluate_into(
            &scratch.linearized.trajectory,
            provider,
            &mut scratch.grad,
        )?;
        self.adapter
            .pull_back_linearized(&scratch.linearized, &scratch.grad, grad);
        self.normalization.chain(grad);
        Ok(value)
    }

    /// R at the model-space chunk `x`, no gradient.
    pub fn value(
        &self,
        x: &[f32],
        horizon: usize,
        provider: Option<&mut dyn RewardProvider>,
    ) -> Result<f64, ConstraintError> {
        self.value_with(x, horizon, provider, &mut ObjectiveScratch::default())
    }

    /// [`value`](Self::value) reusing `scratch`'s buffers.
    pub fn value_with(
        &self,
        x: &[f32],
        horizon: usize,
        provider: Option<&mut dyn RewardProvider>,
        scratch: &mut ObjectiveScratch,
    ) -> Result<f64, ConstraintError> {
        self.normalization.denormalize_into(x, &mut scratch.actions);
        let chunk = ChunkView {
            values: &scratch.actions[..],
            horizon,
            dim: self.normalization.dim(),
        };
        self.adapter.trajectory_into(chunk, &mut scratch.linearized);
        self.constraint
            .evaluate_into(&scratch.linearized.trajectory, provider, &mut scratch.grad)
    }
}
