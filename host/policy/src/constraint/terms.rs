//! Value and analytic gradient of each term kind.

use nalgebra::Vector3;

use super::{ConstraintError, Term, TermKind, VIA_SOFTMIN_TEMPERATURE_M};
use crate::trajectory::{Trajectory, TrajectoryGrad};

pub(super) fn validate(index: usize, term: &Term) -> Result<(), ConstraintError> {
    let number = |field, value: f64| {
        if value.is_finite() && value >= 0.0 {
            Ok(())
        } else {
            Err(ConstraintError::BadNumber {
                index,
                field,
                value,
            })
        }
    };
    let point = |p: &Vector3<f64>| {
        if p.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err(ConstraintError::BadTarget { index })
        }
    };
    number("weight", term.weight)?;
    match &term.kind {
        TermKind::Reach { target } => point(target),
        TermKind::ViaPoint { target, radius_m } => {
            point(target)?;
            number("radius-m", *radius_m)
        }
        TermKind::KeepAbove { height_m } => {
            if height_m.is_finite() {
                Ok(())
            } else {
                Err(ConstraintError::BadNumber {
                    index,
                    field: "height",
                    value: *height_m,
                })
            }
        }
        TermKind::Avoid { center, radius_m } => {
            point(center)?;
            number("radius-m", *radius_m)
        }
        TermKind::Gripper(_) => Ok(()),
    }
}

/// Adds `weight * dR_term/d(trajectory)` into `grad` and returns `weight * R_term`.
pub(super) fn accumulate(
    index: usize,
    term: &Term,
    trajectory: &Trajectory,
    grad: &mut TrajectoryGrad,
) -> Result<f64, ConstraintError> {
    let steps = term.steps.resolve(trajectory.len());
    let w = term.weight;
    let mut value = 0.0;
    match term.kind {
        TermKind::Reach { target } => {
            for t in steps {
                let d = trajectory.ee[t] - target;
                value -= d.norm_squared();
                grad.ee[t] -= 2.0 * w * d;
            }
        }
        TermKind::ViaPoint { target, radius_m } => {
            value = via_point(target, radius_m, trajectory, steps, w, grad);
        }
        TermKind::KeepAbove { height_m } => {
            for t in steps {
                let gap = (height_m - trajectory.ee[t].z).max(0.0);
                value -= gap * gap;
                grad.ee[t].z += 2.0 * w * gap;
            }
        }
        TermKind::Avoid { center, radius_m } => {
            for t in steps {
                let d = trajectory.ee[t] - center;
                let dist = d.norm();
                let depth = (radius_m - dist).max(0.0);
                value -= depth * depth;
                // At the centre the direction is undefined; the gradient is zero there.
                if depth > 0.0 && dist > 0.0 {
                    grad.ee[t] += 2.0 * w * depth * d / dist;
                }
            }
        }
        TermKind::Gripper(state) => {
            if !trajectory.has_gripper() && !steps.is_empty() {
                return Err(ConstraintError::NoGripper { index });
            }
            let want = state.opening();
            for t in steps {
                let d = trajectory.gripper[t] - want;
                value -= d * d;
                grad.gripper[t] -= 2.0 * w * d;
            }
        }
    }
    Ok(w * value)
}

/// R = -relu(m - r)^2 with m = -T log sum_t exp(-d_t / T), the soft minimum of the distances.
/// dm/dd_t = softmax(-d / T)_t; dd_t/dee_t = (ee_t - p) / d_t.
fn via_point(
    target: Vector3<f64>,
    radius_m: f64,
    trajectory: &Trajectory,
    steps: std::ops::Range<usize>,
    w: f64,
    grad: &mut TrajectoryGrad,
) -> f64 {
    if steps.is_empty() {
        return 0.0;
    }
    let temp = VIA_SOFTMIN_TEMPERATURE_M;
    // Distances are recomputed in each pass rather than collected: no allocation per
    // evaluation (guidance evaluates at every integration step).
    let dist = |t: usize| (trajectory.ee[t] - target).norm();
    let closest = steps.clone().map(dist).fold(f64::INFINITY, f64::min);
    let weight = |d: f64| (-(d - closest) / temp).exp();
    let total: f64 = steps.clone().map(|t| weight(dist(t))).sum();
    let soft_min = closest - temp * total.ln();
    let excess = (soft_min - radius_m).max(0.0);
    if excess > 0.0 {
        for t in steps {
            let d = dist(t);
            if d > 0.0 {
                let dir = (trajectory.ee[t] - target) / d;
                grad.ee[t] -= 2.0 * w * excess * (weight(d) / total) * dir;
            }
        }
    }
    -excess * excess
}
