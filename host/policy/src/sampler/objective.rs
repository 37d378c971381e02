//! R and dR/dx on a model-space chunk: denormalise, map to the trajectory, evaluate the
//! constraint, chain back.

use crate::adapter::{ActionAdapter, ChunkView};
use crate::constraint::{Constraint, ConstraintError, RewardProvider};
use crate::normalization::Normalization;

/// The active constraint in the policy's action space.
#[derive(Debug, Clone, Copy)]
pub struct Objective<'a> {
    pub constraint: &'a Constraint,
    pub adapter: &'a ActionAdapter,
    pub normalization: &'a Normalization,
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
        let dim = self.normalization.dim();
        let a = self.normalization.denormalize(x);
        // Sizes are checked when the sampler is set up; a mismatch here is a bug, not bad input.
        let chunk = ChunkView {
            values: &a,
            horizon,
            dim,
        };
        let traj = self.adapter.trajectory(chunk);
        let eval = self.constraint.evaluate(&traj, provider)?;
        self.adapter.pull_back(chunk, &eval.grad, grad);
        self.normalization.chain(grad);
        Ok(eval.value)
    }

    /// R at the model-space chunk `x`, no gradient.
    pub fn value(
        &self,
        x: &[f32],
        horizon: usize,
        provider: Option<&mut dyn RewardProvider>,
    ) -> Result<f64, ConstraintError> {
        let a = self.normalization.denormalize(x);
        let chunk = ChunkView {
            values: &a,
            horizon,
            dim: self.normalization.dim(),
        };
        self.constraint
            .value(&self.adapter.trajectory(chunk), provider)
    }
}
