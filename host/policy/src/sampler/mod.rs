//! The guided sampler (paper eq. 8): Euler integration of the policy's velocity field plus
//! lambda_t times the gradient of the active constraint, evaluated on the intermediate chunk as
//! VLS does, batched over episodes.
//!
//! Each step is `x += dt * v(x, time, ctx) + |dt| * lambda * g(x)` where g = dR/dx (masked and
//! normalised as the [`GuidanceOptions`] say). Adding the gradient with |dt| rather than dt makes
//! every step climb R whichever way the convention runs time: under the paper's (dt > 0) this is
//! eq. 8's v + lambda grad R; under openpi's (dt < 0, the network predicts u = eps - a) it is
//! u - lambda grad R.

mod objective;
mod schedule;

use objective::StepLayout;
pub use objective::{Objective, ObjectiveScratch};
pub use schedule::{AdaptiveSchedule, ScheduleState};

use crate::constraint::{ConstraintError, RewardProvider};
use crate::field::{FieldError, TimeConvention, VelocityField};

/// VLS's options on the guidance gradient.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GuidanceOptions {
    /// Guide only the first H chunk steps (VLS: 10).
    pub first_steps: Option<usize>,
    /// Guide only the position columns (xyz for end-effector spaces).
    pub position_only: bool,
    /// Scale the gradient to unit norm before multiplying by lambda.
    pub normalize: bool,
}

impl GuidanceOptions {
    /// VLS: first 10 steps, xyz only, normalised.
    pub fn vls() -> Self {
        Self {
            first_steps: Some(10),
            position_only: true,
            normalize: true,
        }
    }
}

/// Steering for one episode's chunk.
#[derive(Debug, Clone, Copy)]
pub struct Guidance<'a> {
    pub objective: Objective<'a>,
    /// lambda_t for this control step (fixed, or from [`ScheduleState::lambda`]).
    pub lambda: f64,
    pub options: GuidanceOptions,
}

/// One episode's request: its context, its initial noise and, when steered, its guidance.
pub struct Episode<'a> {
    /// context_dim numbers (the encoder's output for this episode's observation).
    pub context: &'a [f32],
    /// horizon x action_dim standard-normal numbers.
    pub noise: &'a [f32],
    pub guidance: Option<Guidance<'a>>,
    /// Computes the constraint's custom reward, when it has one.
    pub provider: Option<&'a mut dyn RewardProvider>,
}

impl std::fmt::Debug for Episode<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Episode")
            .field("context", &self.context.len())
            .field("noise", &self.noise.len())
            .field("guidance", &self.guidance)
            .field("provider", &self.provider.is_some())
            .finish()
    }
}

/// A sampled chunk in model space (normalised), with R on it when the episode was steered.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub chunk: Vec<f32>,
    pub reward: Option<f64>,
}

/// Why sampling failed.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    #[error(transparent)]
    Field(#[from] FieldError),
    #[error("episode {episode}: {what} has {got} numbers, expected {expected}")]
    Shape {
        episode: usize,
        what: &'static str,
        got: usize,
        expected: usize,
    },
    #[error(
        "episode {episode}: the constraint's action space needs {needed} action dims, the policy has {dim}"
    )]
    Adapter {
        episode: usize,
        needed: usize,
        dim: usize,
    },
    #[error("episode {episode}: constraint: {source}")]
    Constraint {
        episode: usize,
        #[source]
        source: ConstraintError,
    },
    #[error("the sampler needs at least one integration step")]
    NoSteps,
}

/// Integrates a velocity field from noise to a chunk, steering each episode by its guidance.
#[derive(Debug, Clone)]
pub struct GuidedSampler {
    pub steps: usize,
    pub convention: TimeConvention,
    x: Vec<f32>,
    v: Vec<f32>,
    grad: Vec<f64>,
    time: Vec<f32>,
    context: Vec<f32>,
    scratch: ObjectiveScratch,
    /// One per episode of the current call (unused for unguided ones).
    layouts: Vec<StepLayout>,
}

impl GuidedSampler {
    pub fn new(steps: usize, convention: TimeConvention) -> Self {
        Self {
            steps,
            convention,
            x: vec![],
            v: vec![],
            grad: vec![],
            time: vec![],
            context: vec![],
            scratch: ObjectiveScratch::default(),
            layouts: vec![],
        }
    }

    /// Samples one chunk per episode with one batched field call per integration step.
    pub fn sample(
        &mut self,
        field: &mut dyn VelocityField,
        episodes: &mut [Episode<'_>],
    ) -> Result<Vec<Sample>, SampleError> {
        if self.steps == 0 {
            return Err(SampleError::NoSteps);
        }
        let (horizon, dim, cdim) = (field.horizon(), field.action_dim(), field.context_dim());
        let n = horizon * dim;
        self.setup(episodes, horizon, dim, cdim)?;
        for k in 0..self.steps {
            let (time, dt) = self.convention.step(k, self.steps);
            self.time.iter_mut().for_each(|t| *t = time);
            field.velocity(&self.x, &self.time, &self.context, &mut self.v)?;
            for (e, episode) in episodes.iter_mut().enumerate() {
                let range = e * n..(e + 1) * n;
                let x = &mut self.x[range.clone()];
                let v = &self.v[range.clone()];
                let Some(guidance) = episode.guidance else {
                    x.iter_mut().zip(v).for_each(|(xi, vi)| *xi += dt * vi);
                    continue;
                };
                // The gradient at the intermediate chunk x_k, the point the field just saw.
                let grad = &mut self.grad[range];
                let squared = guidance
                    .objective
                    .step_gradient(
                        x,
                        horizon,
                        &self.layouts[e],
                        grad,
                        reborrow(&mut episode.provider),
                        &mut self.scratch,
                    )
                    .map_err(|source| SampleError::Constraint { episode: e, source })?;
                // VLS's normalisation folded into the step rather than dividing every number.
                let norm = squared.sqrt();
                let unit = if guidance.options.normalize && norm > 0.0 && norm.is_finite() {
                    1.0 / norm
                } else {
                    1.0
                };
                let step = unit * f64::from(dt.abs()) * guidance.lambda;
                for ((xi, vi), gi) in x.iter_mut().zip(v).zip(grad.iter()) {
                    *xi += dt * vi + (step * gi) as f32;
                }
            }
        }
        let mut out = Vec::with_capacity(episodes.len());
        for (e, episode) in episodes.iter_mut().enumerate() {
            let chunk = self.x[e * n..(e + 1) * n].to_vec();
            let reward = match episode.guidance {
                Some(g) => Some(
                    g.objective
                        .value_with(
                            &chunk,
                            horizon,
                            reborrow(&mut episode.provider),
                            &mut self.scratch,
                        )
                        .map_err(|source| SampleError::Constraint { episode: e, source })?,
                ),
                None => None,
            };
            out.push(Sample { chunk, reward });
        }
        Ok(out)
    }

    fn setup(
        &mut self,
        episodes: &[Episode<'_>],
        horizon: usize,
        dim: usize,
        cdim: usize,
    ) -> Result<(), SampleError> {
        let n = horizon * dim;
        let b = episodes.len();
        self.x.clear();
        self.context.clear();
        for (e, episode) in episodes.iter().enumerate() {
            let shape = |what, got: usize, expected: usize| SampleError::Shape {
                episode: e,
                what,
                got,
                expected,
            };
            if episode.noise.len() != n {
                return Err(shape("noise", episode.noise.len(), n));
            }
            if episode.context.len() != cdim {
                return Err(shape("context", episode.context.len(), cdim));
            }
            if self.layouts.len() <= e {
                self.layouts.push(StepLayout::default());
            }
            if let Some(g) = &episode.guidance {
                let needed = g.objective.adapter.min_dim();
                if g.objective.normalization.dim() != dim || needed > dim {
                    return Err(SampleError::Adapter {
                        episode: e,
                        needed: needed.max(g.objective.normalization.dim()),
                        dim,
                    });
                }
                // Once here, so that the integration steps need not (and a bad constraint
                // fails before any field call).
                g.objective
                    .constraint
                    .validate()
                    .map_err(|source| SampleError::Constraint { episode: e, source })?;
                self.layouts[e].fill(&g.objective, horizon, &g.options);
            }
            self.x.extend_from_slice(episode.noise);
            self.context.extend_from_slice(episode.context);
        }
        self.v.resize(b * n, 0.0);
        self.grad.resize(b * n, 0.0);
        self.time.resize(b, 0.0);
        Ok(())
    }
}

/// Shortens the provider's trait-object lifetime for one call (no coercion inside `Option`).
fn reborrow<'s>(
    provider: &'s mut Option<&mut dyn RewardProvider>,
) -> Option<&'s mut dyn RewardProvider> {
    match provider {
        Some(p) => Some(&mut **p),
        None => None,
    }
}

#[cfg(test)]
mod tests;
