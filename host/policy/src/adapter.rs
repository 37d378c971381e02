//! Action-space adapters: map an action chunk (horizon x dim, row-major, f32 or f64) to the
//! end-effector [`Trajectory`] the constraints read, and pull dR/d(trajectory) back to
//! dR/d(chunk) by the chain rule.
//!
//! | action space | trajectory | pull-back |
//! |---|---|---|
//! | [`EeDelta`] (LIBERO, VLS) | ee_t = start + scale * sum_{s<=t} a_s[0..3] | dR/da_s = scale * sum_{t>=s} dR/dee_t |
//! | [`EeAbsolute`] | ee_t = a_t[0..3] | identity on the xyz columns |
//! | [`JointPositions`] | ee_t = fk(a_t[0..n]) | dR/dq_t = J(q_t)^T dR/dee_t |
//!
//! The gripper channel, when present, maps linearly to an opening in 0..1 (0 closed, 1 open).

use nalgebra::Vector3;

use crate::trajectory::{Trajectory, TrajectoryGrad};

/// A number an action chunk can be made of.
pub trait Real: Copy + Into<f64> {}
impl Real for f32 {}
impl Real for f64 {}

/// A row-major action chunk of `horizon` steps of `dim` numbers.
#[derive(Debug, Clone, Copy)]
pub struct ChunkView<'a, T> {
    pub values: &'a [T],
    pub horizon: usize,
    pub dim: usize,
}

impl<'a, T: Real> ChunkView<'a, T> {
    /// A view of `values` as `horizon` x `dim`; `None` when the sizes disagree.
    pub fn new(values: &'a [T], horizon: usize, dim: usize) -> Option<Self> {
        (values.len() == horizon * dim).then_some(Self {
            values,
            horizon,
            dim,
        })
    }

    fn at(&self, t: usize, k: usize) -> f64 {
        self.values[t * self.dim + k].into()
    }

    fn xyz(&self, t: usize, first: usize) -> Vector3<f64> {
        Vector3::new(
            self.at(t, first),
            self.at(t, first + 1),
            self.at(t, first + 2),
        )
    }
}

/// Which action column is the gripper and which values mean closed and open.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperChannel {
    pub index: usize,
    pub closed: f64,
    pub open: f64,
}

impl GripperChannel {
    fn opening(&self, a: f64) -> f64 {
        (a - self.closed) / (self.open - self.closed)
    }

    fn d_opening(&self) -> f64 {
        1.0 / (self.open - self.closed)
    }
}

/// Most joints a [`Kinematics`] may have.
pub const MAX_JOINTS: usize = 16;

/// Forward kinematics of an arm: tool-centre-point position and its positional Jacobian.
pub trait Kinematics: std::fmt::Debug + Send + Sync {
    /// Number of joints read from the start of each action row, at most [`MAX_JOINTS`].
    fn joints(&self) -> usize;
    /// TCP position, metres, for joint positions `q` (radians).
    fn position(&self, q: &[f64]) -> Vector3<f64>;
    /// d position / d q: one column (3-vector) per joint, written into `columns`.
    fn jacobian(&self, q: &[f64], columns: &mut [Vector3<f64>]);
}

/// End-effector deltas, LIBERO style: position = start + cumulative sum of a[:, 0..3] * scale.
#[derive(Debug, Clone, PartialEq)]
pub struct EeDelta {
    pub start: Vector3<f64>,
    /// Metres per action unit (0.01 for LIBERO and VLS).
    pub scale: f64,
    pub gripper: Option<GripperChannel>,
}

/// Absolute end-effector positions in a[:, 0..3].
#[derive(Debug, Clone, PartialEq)]
pub struct EeAbsolute {
    pub gripper: Option<GripperChannel>,
}

/// Joint positions in a[:, 0..n] through an arm's forward kinematics.
#[derive(Debug)]
pub struct JointPositions {
    pub kinematics: Box<dyn Kinematics>,
    pub gripper: Option<GripperChannel>,
}

/// An action space: how a chunk becomes an end-effector trajectory.
#[derive(Debug)]
pub enum ActionAdapter {
    EeDelta(EeDelta),
    EeAbsolute(EeAbsolute),
    JointPositions(JointPositions),
}

impl ActionAdapter {
    /// Action columns that carry position (xyz for end-effector spaces, the joints otherwise):
    /// the columns VLS's "guide only xyz" keeps.
    pub fn position_columns(&self) -> std::ops::Range<usize> {
        match self {
            ActionAdapter::EeDelta(_) | ActionAdapter::EeAbsolute(_) => 0..3,
            ActionAdapter::JointPositions(j) => 0..j.kinematics.joints(),
        }
    }

    /// The smallest action dimension this adapter can read.
    pub fn min_dim(&self) -> usize {
        let gripper = self.gripper().map_or(0, |g| g.index + 1);
        self.position_columns().end.max(gripper)
    }

    fn gripper(&self) -> Option<&GripperChannel> {
        match self {
            ActionAdapter::EeDelta(a) => a.gripper.as_ref(),
            ActionAdapter::EeAbsolute(a) => a.gripper.as_ref(),
            ActionAdapter::JointPositions(a) => a.gripper.as_ref(),
        }
    }

    /// The end-effector trajectory of `chunk`. Panics if `chunk.dim < self.min_dim()`, which the
    /// policy loader rules out.
    pub fn trajectory<T: Real>(&self, chunk: ChunkView<'_, T>) -> Trajectory {
        let h = chunk.horizon;
        let ee = match self {
            ActionAdapter::EeDelta(a) => {
                let mut pos = a.start;
                (0..h)
                    .map(|t| {
                        pos += a.scale * chunk.xyz(t, 0);
                        pos
                    })
                    .collect()
            }
            ActionAdapter::EeAbsolute(_) => (0..h).map(|t| chunk.xyz(t, 0)).collect(),
            ActionAdapter::JointPositions(j) => {
                let n = j.kinematics.joints().min(MAX_JOINTS);
                let mut q = [0.0; MAX_JOINTS];
                (0..h)
                    .map(|t| {
                        for (k, qk) in q.iter_mut().enumerate().take(n) {
                            *qk = chunk.at(t, k);
                        }
                        j.kinematics.position(&q[..n])
                    })
                    .collect()
            }
        };
        let gripper = match self.gripper() {
            Some(g) => (0..h).map(|t| g.opening(chunk.at(t, g.index))).collect(),
            None => Vec::new(),
        };
        Trajectory { ee, gripper }
    }

    /// dR/d(chunk) from dR/d(trajectory), written into `out` (horizon x dim, overwritten).
    pub fn pull_back<T: Real>(
        &self,
        chunk: ChunkView<'_, T>,
        grad: &TrajectoryGrad,
        out: &mut [f64],
    ) {
        let (h, dim) = (chunk.horizon, chunk.dim);
        out.iter_mut().for_each(|x| *x = 0.0);
        match self {
            ActionAdapter::EeDelta(a) => {
                let mut acc = Vector3::zeros();
                for t in (0..h).rev() {
                    acc += grad.ee[t];
                    for k in 0..3 {
                        out[t * dim + k] = a.scale * acc[k];
                    }
                }
            }
            ActionAdapter::EeAbsolute(_) => {
                for t in 0..h {
                    for k in 0..3 {
                        out[t * dim + k] = grad.ee[t][k];
                    }
                }
            }
            ActionAdapter::JointPositions(j) => {
                let n = j.kinematics.joints().min(MAX_JOINTS);
                let mut q = [0.0; MAX_JOINTS];
                let mut columns = [Vector3::zeros(); MAX_JOINTS];
                for t in 0..h {
                    for (k, qk) in q.iter_mut().enumerate().take(n) {
                        *qk = chunk.at(t, k);
                    }
                    j.kinematics.jacobian(&q[..n], &mut columns[..n]);
                    for (k, col) in columns.iter().enumerate().take(n) {
                        out[t * dim + k] = col.dot(&grad.ee[t]);
                    }
                }
            }
        }
        if let Some(g) = self.gripper() {
            for (t, dg) in grad.gripper.iter().enumerate().take(h) {
                out[t * dim + g.index] += dg * g.d_opening();
            }
        }
    }
}

#[cfg(test)]
mod tests;
