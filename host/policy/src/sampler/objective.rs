//! R and dR/dx on a model-space chunk: denormalise, map to the trajectory, evaluate the
//! constraint, chain back.

use crate::adapter::{ActionAdapter, ChunkView, Linearized};
use crate::constraint::{Constraint, ConstraintError, RewardProvider};
use crate::normalization::Normalization;
use crate::trajectory::TrajectoryGrad;

use super::GuidanceOptions;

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

/// One guided chunk's normalisation and VLS mask spread over its numbers, laid out once per
/// [`GuidedSampler::sample`](super::GuidedSampler::sample) call so that the gradient of every
/// integration step is a few flat passes.
#[derive(Debug, Clone, Default)]
pub(crate) struct StepLayout {
    std: Vec<f64>,
    mean: Vec<f64>,
    /// dR/da to the masked dR/dx: std where the options keep a number, 0 where they drop it.
    chain: Vec<f64>,
}

impl StepLayout {
    /// Lays out `objective`'s normalisation over `horizon` rows and the mask `options` ask for
    /// (first rows only, position columns only).
    pub(crate) fn fill(
        &mut self,
        objective: &Objective<'_>,
        horizon: usize,
        options: &GuidanceOptions,
    ) {
        let norm = objective.normalization;
        let rows = options.first_steps.unwrap_or(usize::MAX);
        let cols = objective.adapter.position_columns();
        self.std.clear();
        self.mean.clear();
        self.chain.clear();
        for t in 0..horizon {
            self.std.extend_from_slice(&norm.std);
            self.mean.extend_from_slice(&norm.mean);
            self.chain.extend(norm.std.iter().enumerate().map(|(k, s)| {
                let keep = t < rows && (!options.position_only || cols.contains(&k));
                if keep { *s } else { 0.0 }
            }));
        }
    }
}

impl Objective<'_> {
    /// The gradient the sampler steps with: dR/dx at the model-space chunk `x`, masked as
    /// `layout` says, into `grad`; returns its squared norm. Does not validate the constraint:
    /// the sampler validates it once before the integration (elsewhere use
    /// [`evaluate_with`](Self::evaluate_with)).
    pub(crate) fn step_gradient(
        &self,
        x: &[f32],
        horizon: usize,
        layout: &StepLayout,
        grad: &mut [f64],
        provider: Option<&mut dyn RewardProvider>,
        scratch: &mut ObjectiveScratch,
    ) -> Result<f64, ConstraintError> {
        let actions = &mut scratch.actions;
        actions.resize(x.len(), 0.0);
        for (((a, x), s), m) in actions.iter_mut().zip(x).zip(&layout.std).zip(&layout.mean) {
            *a = f64::from(*x) * s + m;
        }
        self.gradient_at_actions(horizon, provider, scratch, grad, false)?;
        // Chain rule and mask in one pass, with four running sums of the squares (one chain of
        // dependent additions would wait on each one's latency).
        let mut sums = [0.0f64; 4];
        let (quads, rest) = grad.as_chunks_mut::<4>();
        let (chain_quads, chain_rest) = layout.chain.as_chunks::<4>();
        for (quad, chain) in quads.iter_mut().zip(chain_quads) {
            for ((g, c), s) in quad.iter_mut().zip(chain).zip(&mut sums) {
                *g *= c;
                *s += *g * *g;
            }
        }
        let mut tail = 0.0;
        for (g, c) in rest.iter_mut().zip(chain_rest) {
            *g *= c;
            tail += *g * *g;
        }
        Ok((sums[0] + sums[1]) + (sums[2] + sums[3]) + tail)
    }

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
        self.normalization.denormalize_into(x, &mut scratch.actions);
        let value = self.gradient_at_actions(horizon, provider, scratch, grad, true)?;
        self.normalization.chain(grad);
        Ok(value)
    }

    /// R and dR/d(actions) at the chunk in `scratch.actions`, into `grad`: one pass of the
    /// kinematics gives the trajectory and the Jacobians the pull-back needs. `validate`: check
    /// the constraint first (callers that validated it once pass false).
    fn gradient_at_actions(
        &self,
        horizon: usize,
        provider: Option<&mut dyn RewardProvider>,
        scratch: &mut ObjectiveScratch,
        grad: &mut [f64],
        validate: bool,
    ) -> Result<f64, ConstraintError> {
        // Sizes are checked when the sampler is set up; a mismatch here is a bug, not bad input.
        let chunk = ChunkView {
            values: &scratch.actions[..],
            horizon,
            dim: self.normalization.dim(),
        };
        self.adapter.linearize(chunk, &mut scratch.linearized);
        let (trajectory, trajectory_grad) = (&scratch.linearized.trajectory, &mut scratch.grad);
        let value = if validate {
            self.constraint
                .evaluate_into(trajectory, provider, trajectory_grad)?
        } else {
            self.constraint
                .accumulate_into(trajectory, provider, trajectory_grad)?
        };
        self.adapter
            .pull_back_linearized(&scratch.linearized, &scratch.grad, grad);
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
