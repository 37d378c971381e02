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

use hymes_so101::{PACKED_ROWS, PackedColumn};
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

/// Forward kinematics of an arm: tool-centre-point position and its positional Jacobian.
pub trait Kinematics: std::fmt::Debug + Send + Sync {
    /// Number of joints read from the start of each action row.
    fn joints(&self) -> usize;
    /// TCP position, metres, for joint positions `q` (radians).
    fn position(&self, q: &[f64]) -> Vector3<f64>;
    /// d position / d q: one column (3-vector) per joint, written into `columns`.
    fn jacobian(&self, q: &[f64], columns: &mut [Vector3<f64>]);

    /// TCP positions of many configurations: row r's joints are `q[r * n..(r + 1) * n]` with
    /// n = [`joints`](Self::joints), its position goes to `positions[r]`. The default calls
    /// [`position`](Self::position) per row; arms with a batched path override it.
    fn positions(&self, q: &[f64], positions: &mut [Vector3<f64>]) {
        let n = self.joints();
        for (r, p) in positions.iter_mut().enumerate() {
            *p = self.position(&q[r * n..(r + 1) * n]);
        }
    }

    /// [`positions`](Self::positions) and the Jacobians with them: row r's columns go to
    /// `columns[r * n..(r + 1) * n]`. This is what guidance linearises a chunk with at every
    /// integration step; an arm may compute it in single precision (the policy's own), to
    /// about 1e-6 relative.
    fn positions_and_jacobians(
        &self,
        q: &[f64],
        positions: &mut [Vector3<f64>],
        columns: &mut [Vector3<f64>],
    ) {
        let n = self.joints();
        for (r, p) in positions.iter_mut().enumerate() {
            let rows = r * n..(r + 1) * n;
            *p = self.position(&q[rows.clone()]);
            self.jacobian(&q[rows.clone()], &mut columns[rows]);
        }
    }

    /// [`positions_and_jacobians`](Self::positions_and_jacobians) with the Jacobians packed
    /// eight rows a block as hymes-so101's batched path leaves them: `packed[b * n + i]` is
    /// joint i's column for rows 8b..8b+8 (resized here). Returns `false`, having written
    /// nothing, for an arm without such a path (the default); the adapter then unpacks nothing
    /// and pulls a gradient back eight rows at a time.
    fn positions_and_packed_jacobians(
        &self,
        q: &[f64],
        positions: &mut [Vector3<f64>],
        packed: &mut Vec<PackedColumn>,
    ) -> bool {
        let _ = (q, positions, packed);
        false
    }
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

/// A chunk's trajectory together with what [`ActionAdapter::pull_back_linearized`] needs to chain
/// a gradient back at that chunk (for joint spaces, every row's Jacobian). Reusing one across
/// calls reuses its buffers: a guided Euler step then allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct Linearized {
    pub trajectory: Trajectory,
    horizon: usize,
    dim: usize,
    /// Joint spaces: the joint columns of the chunk, horizon x joints.
    q: Vec<f64>,
    /// Joint spaces: d ee_t / d q_t, `joints` columns per row (unless `packed` holds them).
    columns: Vec<Vector3<f64>>,
    /// Joint spaces whose arm packs its Jacobians: eight rows a column, block-major.
    packed: Vec<PackedColumn>,
    is_packed: bool,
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
        let mut lin = Linearized::default();
        self.fill(chunk, &mut lin, false);
        lin.trajectory
    }

    /// [`trajectory`](Self::trajectory) into `lin.trajectory`, reusing `lin`'s buffers (the
    /// derivative is not computed: `lin` cannot be pulled back through afterwards).
    pub fn trajectory_into<T: Real>(&self, chunk: ChunkView<'_, T>, lin: &mut Linearized) {
        self.fill(chunk, lin, false);
    }

    /// The trajectory of `chunk` and the adapter's derivative at it, into `lin` (overwritten).
    /// Panics if `chunk.dim < self.min_dim()`.
    pub fn linearize<T: Real>(&self, chunk: ChunkView<'_, T>, lin: &mut Linearized) {
        self.fill(chunk, lin, true);
    }

    fn fill<T: Real>(&self, chunk: ChunkView<'_, T>, lin: &mut Linearized, jacobian: bool) {
        let h = chunk.horizon;
        lin.horizon = h;
        lin.dim = chunk.dim;
        lin.is_packed = false;
        let ee = &mut lin.trajectory.ee;
        match self {
            ActionAdapter::EeDelta(a) => {
                let mut pos = a.start;
                ee.clear();
                ee.extend((0..h).map(|t| {
                    pos += a.scale * chunk.xyz(t, 0);
                    pos
                }));
            }
            ActionAdapter::EeAbsolute(_) => {
                ee.clear();
                ee.extend((0..h).map(|t| chunk.xyz(t, 0)));
            }
            ActionAdapter::JointPositions(j) => {
                let n = j.kinematics.joints();
                lin.q.resize(h * n, 0.0);
                for t in 0..h {
                    let row = &chunk.values[t * chunk.dim..t * chunk.dim + n];
                    for (q, a) in lin.q[t * n..(t + 1) * n].iter_mut().zip(row) {
                        *q = (*a).into();
                    }
                }
                // Every position is written below; only rows new to the buffer are zeroed.
                ee.resize(h, Vector3::zeros());
                lin.is_packed = jacobian
                    && n <= MAX_PACKED_JOINTS
                    && j.kinematics
                        .positions_and_packed_jacobians(&lin.q, ee, &mut lin.packed);
                if lin.is_packed {
                    lin.columns.clear();
                } else if jacobian {
                    lin.columns.resize(h * n, Vector3::zeros());
                    j.kinematics
                        .positions_and_jacobians(&lin.q, ee, &mut lin.columns);
                } else {
                    lin.columns.clear();
                    j.kinematics.positions(&lin.q, ee);
                }
            }
        }
        let gripper = &mut lin.trajectory.gripper;
        gripper.clear();
        if let Some(g) = self.gripper() {
            gripper.extend((0..h).map(|t| g.opening(chunk.at(t, g.index))));
        }
    }

    /// dR/d(chunk) from dR/d(trajectory), written into `out` (horizon x dim, overwritten).
    pub fn pull_back<T: Real>(
        &self,
        chunk: ChunkView<'_, T>,
        grad: &TrajectoryGrad,
        out: &mut [f64],
    ) {
        let mut lin = Linearized::default();
        self.linearize(chunk, &mut lin);
        self.pull_back_linearized(&lin, grad, out);
    }

    /// dR/d(chunk) at the chunk `lin` was [linearised](Self::linearize) at, from dR/d(trajectory),
    /// written into `out` (horizon x dim, overwritten).
    pub fn pull_back_linearized(&self, lin: &Linearized, grad: &TrajectoryGrad, out: &mut [f64]) {
        let (h, dim) = (lin.horizon, lin.dim);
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
                let n = j.kinematics.joints();
                if lin.is_packed {
                    pull_back_packed(&lin.packed, n, &grad.ee[..h], out, dim);
                } else if n > 0 {
                    debug_assert_eq!(
                        lin.columns.len(),
                        h * n,
                        "pull back through what linearize filled, not trajectory_into"
                    );
                    let rows = out.chunks_mut(dim).zip(lin.columns.chunks_exact(n));
                    for ((out, columns), g) in rows.zip(&grad.ee).take(h) {
                        for (o, col) in out.iter_mut().zip(columns) {
                            *o = col.dot(g);
                        }
                    }
                }
            }
        }
        if let Some(g) = self.gripper() {
            let d_opening = g.d_opening();
            for (t, dg) in grad.gripper.iter().enumerate().take(h) {
                out[t * dim + g.index] += dg * d_opening;
            }
        }
    }
}

/// The most joints [`pull_back_packed`] takes (an arm with more unpacks its columns).
const MAX_PACKED_JOINTS: usize = 8;

/// dR/dq_t = J_t^T dR/dee_t for every row, eight rows at a time through packed columns
/// (`packed[b * n + i]`: joint i, rows 8b..8b+8), into the first `n` numbers of each
/// `dim`-number row of `out`. `n` is at most [`MAX_PACKED_JOINTS`].
fn pull_back_packed(
    packed: &[PackedColumn],
    n: usize,
    grad: &[Vector3<f64>],
    out: &mut [f64],
    dim: usize,
) {
    for (b, (rows, block)) in grad
        .chunks(PACKED_ROWS)
        .zip(packed.chunks_exact(n.max(1)))
        .enumerate()
    {
        let (mut gx, mut gy, mut gz) = (
            [0.0f64; PACKED_ROWS],
            [0.0; PACKED_ROWS],
            [0.0; PACKED_ROWS],
        );
        for (l, row) in rows.iter().enumerate() {
            (gx[l], gy[l], gz[l]) = (row.x, row.y, row.z);
        }
        // d[i][l]: joint i of row 8b + l.
        let mut d = [[0.0f64; PACKED_ROWS]; MAX_PACKED_JOINTS];
        for ([cx, cy, cz], d) in block.iter().zip(&mut d) {
            for l in 0..PACKED_ROWS {
                d[l] =
                    f64::from(cx[l]) * gx[l] + f64::from(cy[l]) * gy[l] + f64::from(cz[l]) * gz[l];
            }
        }
        let first = b * PACKED_ROWS;
        for (l, row) in out[first * dim..]
            .chunks_mut(dim)
            .take(rows.len())
            .enumerate()
        {
            for (o, d) in row[..n].iter_mut().zip(&d) {
                *o = d[l];
            }
        }
    }
}

#[cfg(test)]
mod tests;
