//! The constraint R_t a program selects, as native types mirroring the WIT `constraint`
//! (wit/v0.1.0/program.wit), and its evaluation with analytic gradients.
//!
//! A constraint is a weighted sum of terms over the end-effector [`Trajectory`] of a chunk, plus an
//! optional reward the program computes itself (`custom`), whose value and gradient come from a
//! [`RewardProvider`] (in production: the sandboxed guest's `reward` export). Every term is a
//! reward: higher is better, at most 0. Targets reach this crate already grounded to points: the
//! loop resolves keypoint names before building a [`Constraint`].
//!
//! | term | R (times `weight`) | over |
//! |---|---|---|
//! | reach(p) | -sum_t ‖ee_t - p‖² | selected steps |
//! | via-point(p, r) | -relu(softmin_t ‖ee_t - p‖ - r)² | selected steps, soft minimum |
//! | keep-above(h) | -sum_t relu(h - z_t)² | selected steps |
//! | avoid(c, r) | -sum_t relu(r - ‖ee_t - c‖)² | selected steps |
//! | gripper(g*) | -sum_t (g_t - g*)², open = 1, closed = 0 | selected steps |

mod terms;

use nalgebra::Vector3;

use crate::trajectory::{RewardValue, Trajectory, TrajectoryGrad};

/// Soft-minimum temperature of the via-point term, metres: distances this much above the
/// closest one weigh e^-1 as much.
pub const VIA_SOFTMIN_TEMPERATURE_M: f64 = 0.01;

/// Which steps of the chunk a term applies to (the WIT `steps`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Steps {
    /// Every step.
    All,
    /// The last step only (the paper's ee(a), eq. 7).
    Last,
    /// The first n steps.
    First(u32),
    /// Steps start..end, end exclusive.
    Range { start: u32, end: u32 },
}

impl Steps {
    /// The chunk steps selected in a chunk of `horizon` steps, clamped to the chunk (possibly empty).
    pub fn resolve(&self, horizon: usize) -> std::ops::Range<usize> {
        match *self {
            Steps::All => 0..horizon,
            Steps::Last => horizon.saturating_sub(1)..horizon,
            Steps::First(n) => 0..(n as usize).min(horizon),
            Steps::Range { start, end } => {
                let end = (end as usize).min(horizon);
                (start as usize).min(end)..end
            }
        }
    }
}

/// Desired gripper state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GripperState {
    Open,
    Closed,
}

impl GripperState {
    /// The opening this state asks for: open = 1, closed = 0.
    pub fn opening(self) -> f64 {
        match self {
            GripperState::Open => 1.0,
            GripperState::Closed => 0.0,
        }
    }
}

/// One differentiable term (the WIT `term-kind`), targets grounded to points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TermKind {
    Reach { target: Vector3<f64> },
    ViaPoint { target: Vector3<f64>, radius_m: f64 },
    KeepAbove { height_m: f64 },
    Avoid { center: Vector3<f64>, radius_m: f64 },
    Gripper(GripperState),
}

/// A weighted term over some chunk steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Term {
    pub kind: TermKind,
    /// Non-negative, finite.
    pub weight: f64,
    pub steps: Steps,
}

impl Term {
    /// A term with weight 1 over `steps`.
    pub fn new(kind: TermKind, steps: Steps) -> Self {
        Self {
            kind,
            weight: 1.0,
            steps,
        }
    }

    /// The same term with another weight.
    pub fn weighted(self, weight: f64) -> Self {
        Self { weight, ..self }
    }
}

/// A reward the program computes itself (the WIT `program-reward`).
#[derive(Debug, Clone, PartialEq)]
pub struct CustomReward {
    /// Passed back to the provider so one program can offer several rewards.
    pub key: String,
    pub params: Vec<f64>,
    pub weight: f64,
}

/// The constraint R_t: the sum of `terms`, plus the program's own reward when `custom` is set.
/// No terms and no custom reward means "do not steer".
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Constraint {
    pub terms: Vec<Term>,
    pub custom: Option<CustomReward>,
}

/// Computes a program's own reward and its gradient (the WIT `reward` interface).
pub trait RewardProvider {
    /// R and dR/d(trajectory) for `key` with `params`; an error is the program's message.
    fn reward(
        &mut self,
        key: &str,
        params: &[f64],
        trajectory: &Trajectory,
    ) -> Result<RewardValue, String>;
}

impl<F> RewardProvider for F
where
    F: FnMut(&str, &[f64], &Trajectory) -> Result<RewardValue, String>,
{
    fn reward(
        &mut self,
        key: &str,
        params: &[f64],
        trajectory: &Trajectory,
    ) -> Result<RewardValue, String> {
        self(key, params, trajectory)
    }
}

/// Why a constraint could not be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConstraintError {
    #[error("term {index}: {field} must be finite and non-negative, got {value}")]
    BadNumber {
        index: usize,
        field: &'static str,
        value: f64,
    },
    #[error("term {index}: target has a non-finite coordinate")]
    BadTarget { index: usize },
    #[error("term {index}: a gripper term needs an action space with a gripper channel")]
    NoGripper { index: usize },
    #[error("the constraint has a custom reward `{key}` but no reward provider was given")]
    NoProvider { key: String },
    #[error("custom reward `{key}` failed: {message}")]
    Custom { key: String, message: String },
    #[error(
        "custom reward `{key}` returned {field} of length {got}, the trajectory has {expected} steps"
    )]
    CustomShape {
        key: String,
        field: &'static str,
        got: usize,
        expected: usize,
    },
    #[error("custom reward `{key}` returned a non-finite value or gradient")]
    CustomNotFinite { key: String },
    #[error("custom reward weight must be finite and non-negative, got {0}")]
    CustomWeight(f64),
}

impl Constraint {
    /// A constraint of these terms, without a custom reward.
    pub fn of(terms: impl IntoIterator<Item = Term>) -> Self {
        Self {
            terms: terms.into_iter().collect(),
            custom: None,
        }
    }

    /// True when the constraint asks for no steering.
    pub fn is_empty(&self) -> bool {
        self.terms.is_empty() && self.custom.is_none()
    }

    /// Checks weights, radii and targets before any evaluation.
    pub fn validate(&self) -> Result<(), ConstraintError> {
        for (index, term) in self.terms.iter().enumerate() {
            terms::validate(index, term)?;
        }
        if let Some(custom) = &self.custom
            && !(custom.weight.is_finite() && custom.weight >= 0.0)
        {
            return Err(ConstraintError::CustomWeight(custom.weight));
        }
        Ok(())
    }

    /// R on `trajectory`, without its gradient.
    pub fn value(
        &self,
        trajectory: &Trajectory,
        provider: Option<&mut dyn RewardProvider>,
    ) -> Result<f64, ConstraintError> {
        self.evaluate(trajectory, provider).map(|r| r.value)
    }

    /// R and dR/d(trajectory).
    pub fn evaluate(
        &self,
        trajectory: &Trajectory,
        provider: Option<&mut dyn RewardProvider>,
    ) -> Result<RewardValue, ConstraintError> {
        let mut grad = TrajectoryGrad::default();
        let value = self.evaluate_into(trajectory, provider, &mut grad)?;
        Ok(RewardValue { value, grad })
    }

    /// R, with dR/d(trajectory) written into `grad` (reshaped to the trajectory and overwritten;
    /// its buffers are reused).
    pub fn evaluate_into(
        &self,
        trajectory: &Trajectory,
        provider: Option<&mut dyn RewardProvider>,
        grad: &mut TrajectoryGrad,
    ) -> Result<f64, ConstraintError> {
        self.validate()?;
        self.accumulate_into(trajectory, provider, grad)
    }

    /// [`evaluate_into`](Self::evaluate_into) without validating first: for callers that
    /// validated this constraint once before evaluating it many times.
    pub(crate) fn accumulate_into(
        &self,
        trajectory: &Trajectory,
        provider: Option<&mut dyn RewardProvider>,
        grad: &mut TrajectoryGrad,
    ) -> Result<f64, ConstraintError> {
        grad.reset_like(trajectory);
        let mut value = 0.0;
        for (index, term) in self.terms.iter().enumerate() {
            if term.weight == 0.0 {
                continue;
            }
            value += terms::accumulate(index, term, trajectory, grad)?;
        }
        if let Some(custom) = &self.custom {
            value += custom_term(custom, trajectory, provider, grad)?;
        }
        Ok(value)
    }
}

fn custom_term(
    custom: &CustomReward,
    trajectory: &Trajectory,
    provider: Option<&mut dyn RewardProvider>,
    grad: &mut TrajectoryGrad,
) -> Result<f64, ConstraintError> {
    let key = || custom.key.clone();
    let provider = provider.ok_or_else(|| ConstraintError::NoProvider { key: key() })?;
    let got = provider
        .reward(&custom.key, &custom.params, trajectory)
        .map_err(|message| ConstraintError::Custom {
            key: key(),
            message,
        })?;
    let shape = |field, got: usize, expected: usize| ConstraintError::CustomShape {
        key: key(),
        field,
        got,
        expected,
    };
    if got.grad.ee.len() != trajectory.ee.len() {
        return Err(shape("grad-ee", got.grad.ee.len(), trajectory.ee.len()));
    }
    // A program may leave the gripper gradient empty; otherwise it must match.
    if !got.grad.gripper.is_empty() && got.grad.gripper.len() != trajectory.gripper.len() {
        return Err(shape(
            "grad-gripper",
            got.grad.gripper.len(),
            trajectory.gripper.len(),
        ));
    }
    let finite = got.value.is_finite()
        && got.grad.ee.iter().all(|g| g.iter().all(|x| x.is_finite()))
        && got.grad.gripper.iter().all(|g| g.is_finite());
    if !finite {
        return Err(ConstraintError::CustomNotFinite { key: key() });
    }
    for (acc, g) in grad.ee.iter_mut().zip(&got.grad.ee) {
        *acc += custom.weight * g;
    }
    for (acc, g) in grad.gripper.iter_mut().zip(&got.grad.gripper) {
        *acc += custom.weight * g;
    }
    Ok(custom.weight * got.value)
}

#[cfg(test)]
mod tests;
