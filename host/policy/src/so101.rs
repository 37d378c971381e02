//! The SO-101 arm as an action space: joint positions (five arm joints, then the jaw, radians)
//! through hymes-so101's forward kinematics and positional Jacobian.

use nalgebra::Vector3;

use crate::adapter::{ActionAdapter, GripperChannel, JointPositions, Kinematics};

/// hymes-so101's tool-centre-point kinematics.
#[derive(Debug, Clone, Copy, Default)]
pub struct So101Kinematics;

fn joints(q: &[f64]) -> hymes_so101::Joints {
    let mut out = [0.0; hymes_so101::ARM_JOINTS];
    for (o, v) in out.iter_mut().zip(q) {
        *o = *v;
    }
    out
}

impl Kinematics for So101Kinematics {
    fn joints(&self) -> usize {
        hymes_so101::ARM_JOINTS
    }

    fn position(&self, q: &[f64]) -> Vector3<f64> {
        hymes_so101::tcp_position(&joints(q))
    }

    fn jacobian(&self, q: &[f64], columns: &mut [Vector3<f64>]) {
        let j = hymes_so101::tcp_jacobian(&joints(q));
        for (i, c) in columns.iter_mut().enumerate().take(hymes_so101::ARM_JOINTS) {
            *c = j.column(i).into_owned();
        }
    }

    /// hymes-so101's batched path: every row in one vectorised pass of the chain.
    fn positions(&self, q: &[f64], positions: &mut [Vector3<f64>]) {
        let (rows, _) = q.as_chunks::<{ hymes_so101::ARM_JOINTS }>();
        hymes_so101::tcp_positions(&rows[..positions.len()], positions);
    }

    /// hymes-so101's batched path in single precision (eight rows an AVX2 instruction; within
    /// 3e-7 of the f64 chain inside the joint limits): positions and Jacobians from the same
    /// frames.
    fn positions_and_packed_jacobians(
        &self,
        q: &[f64],
        positions: &mut [Vector3<f64>],
        packed: &mut Vec<hymes_so101::PackedColumn>,
    ) -> bool {
        let n = positions.len();
        let (rows, _) = q.as_chunks::<{ hymes_so101::ARM_JOINTS }>();
        let blocks = n.div_ceil(hymes_so101::PACKED_ROWS);
        packed.resize(
            blocks * hymes_so101::ARM_JOINTS,
            [[0.0; hymes_so101::PACKED_ROWS]; 3],
        );
        hymes_so101::tcp_kinematics_packed(&rows[..n], positions, packed);
        true
    }

    /// The same numbers as [`positions_and_packed_jacobians`](Self::positions_and_packed_jacobians),
    /// unpacked row by row.
    fn positions_and_jacobians(
        &self,
        q: &[f64],
        positions: &mut [Vector3<f64>],
        columns: &mut [Vector3<f64>],
    ) {
        let n = positions.len();
        let (rows, _) = q.as_chunks::<{ hymes_so101::ARM_JOINTS }>();
        let (jacobians, _) = columns.as_chunks_mut::<{ hymes_so101::ARM_JOINTS }>();
        hymes_so101::tcp_kinematics_f32(&rows[..n], positions, &mut jacobians[..n]);
    }
}

/// The SO-101 gripper column: the jaw angle (column 5), closed and open at the jaw's limits.
pub fn so101_gripper() -> GripperChannel {
    let (closed, open) = hymes_so101::GRIPPER_JAW_LIMITS_RAD;
    GripperChannel {
        index: hymes_so101::ARM_JOINTS,
        closed,
        open,
    }
}

/// Joint-position actions of the SO-101 (six columns: five joints, jaw).
pub fn so101_adapter() -> ActionAdapter {
    ActionAdapter::JointPositions(JointPositions {
        kinematics: Box::new(So101Kinematics),
        gripper: Some(so101_gripper()),
    })
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::adapter::ChunkView;
    use crate::constraint::{Constraint, GripperState, Steps, Term, TermKind};
    use crate::testing::{assert_close, numeric_grad};
    use crate::trajectory::TrajectoryGrad;

    proptest! {
        #[test]
        fn so101_chain_matches_finite_differences(values in proptest::collection::vec(-1.0..1.0f64, 3 * 6)) {
            let adapter = so101_adapter();
            let c = Constraint::of([
                Term::new(TermKind::Reach { target: Vector3::new(0.2, 0.05, 0.1) }, Steps::All),
                Term::new(TermKind::KeepAbove { height_m: 0.3 }, Steps::Last),
                Term::new(TermKind::Gripper(GripperState::Open), Steps::First(2)),
            ]);
            let r = |v: &[f64]| c.value(&adapter.trajectory(ChunkView { values: v, horizon: 3, dim: 6 }), None).expect("valid");
            let chunk = ChunkView { values: &values[..], horizon: 3, dim: 6 };
            let eval = c.evaluate(&adapter.trajectory(chunk), None).expect("valid");
            let mut analytic = vec![0.0; values.len()];
            adapter.pull_back(chunk, &eval.grad, &mut analytic);
            assert_close(&analytic, &numeric_grad(&values, 1e-6, r), 1e-4);
        }
    }

    /// So101Kinematics with fewer of its paths: `PerRow` goes one row at a time through
    /// hymes-so101's reference functions; `Unpacked` has the batched columns but not the packed
    /// ones.
    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Without {
        PerRow,
        Unpacked,
    }

    impl Kinematics for Without {
        fn joints(&self) -> usize {
            So101Kinematics.joints()
        }
        fn position(&self, q: &[f64]) -> Vector3<f64> {
            So101Kinematics.position(q)
        }
        fn jacobian(&self, q: &[f64], columns: &mut [Vector3<f64>]) {
            So101Kinematics.jacobian(q, columns)
        }
        fn positions_and_jacobians(
            &self,
            q: &[f64],
            positions: &mut [Vector3<f64>],
            columns: &mut [Vector3<f64>],
        ) {
            if *self == Without::Unpacked {
                return So101Kinematics.positions_and_jacobians(q, positions, columns);
            }
            let n = self.joints();
            for (r, p) in positions.iter_mut().enumerate() {
                *p = self.position(&q[r * n..(r + 1) * n]);
                self.jacobian(&q[r * n..(r + 1) * n], &mut columns[r * n..(r + 1) * n]);
            }
        }
    }

    proptest! {
        #[test]
        fn packed_pull_back_is_the_unpacked_one(
            values in proptest::collection::vec(-2.0..2.0f64, 0..=19 * 6),
            g in proptest::collection::vec(-5.0..5.0f64, 19 * 4),
        ) {
            let horizon = values.len() / 6;
            let values = &values[..horizon * 6];
            let chunk = ChunkView { values, horizon, dim: 6 };
            let grad = TrajectoryGrad {
                ee: (0..horizon).map(|t| Vector3::new(g[4 * t], g[4 * t + 1], g[4 * t + 2])).collect(),
                gripper: (0..horizon).map(|t| g[4 * t + 3]).collect(),
            };
            let unpacked = ActionAdapter::JointPositions(JointPositions {
                kinematics: Box::new(Without::Unpacked),
                gripper: Some(so101_gripper()),
            });
            let (mut a, mut b) = (vec![f64::NAN; values.len()], vec![f64::NAN; values.len()]);
            so101_adapter().pull_back(chunk, &grad, &mut a);
            unpacked.pull_back(chunk, &grad, &mut b);
            prop_assert_eq!(a, b);
        }

        #[test]
        fn batched_kinematics_agree_with_the_per_row_reference(
            q in proptest::collection::vec(-3.0..3.0f64, 0..=13 * 5)
        ) {
            let rows = q.len() / 5;
            let q = &q[..rows * 5];
            let (mut p, mut c) = (vec![Vector3::zeros(); rows], vec![Vector3::zeros(); rows * 5]);
            let (mut rp, mut rc) = (p.clone(), c.clone());
            So101Kinematics.positions_and_jacobians(q, &mut p, &mut c);
            Without::PerRow.positions_and_jacobians(q, &mut rp, &mut rc);
            // Linearisation runs in single precision; positions alone in f64, to rounding.
            for (a, b) in p.iter().zip(&rp).chain(c.iter().zip(&rc)) {
                prop_assert!((a - b).amax() < 1e-6, "{a} vs {b}");
            }
            let mut only = vec![Vector3::zeros(); rows];
            So101Kinematics.positions(q, &mut only);
            for (a, b) in only.iter().zip(&rp) {
                prop_assert!((a - b).amax() < 1e-12, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn trajectory_is_hymes_so101_forward_kinematics() {
        let q = hymes_so101::HOME_RAD;
        let mut row = q.to_vec();
        row.push(hymes_so101::GRIPPER_JAW_LIMITS_RAD.1);
        let traj = so101_adapter().trajectory(ChunkView {
            values: &row[..],
            horizon: 1,
            dim: 6,
        });
        // The adapter takes hymes-so101's batched path; it agrees with the reference to rounding.
        assert!((traj.ee[0] - hymes_so101::tcp_position(&q)).amax() < 1e-12);
        assert!((traj.gripper[0] - 1.0).abs() < 1e-12);
    }
}
