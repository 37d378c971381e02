use nalgebra::Vector3;
use proptest::prelude::*;

use super::*;
use crate::constraint::{Constraint, GripperState, Steps, Term, TermKind};
use crate::testing::{assert_close, numeric_grad};

/// A three-joint arm: base yaw, then a planar two-link arm (0.3 m, 0.2 m) in the yawed plane.
#[derive(Debug)]
struct ToyArm;

impl Kinematics for ToyArm {
    fn joints(&self) -> usize {
        3
    }
    fn position(&self, q: &[f64]) -> Vector3<f64> {
        let r = 0.3 * q[1].cos() + 0.2 * (q[1] + q[2]).cos();
        let z = 0.3 * q[1].sin() + 0.2 * (q[1] + q[2]).sin();
        Vector3::new(r * q[0].cos(), r * q[0].sin(), z)
    }
    fn jacobian(&self, q: &[f64], columns: &mut [Vector3<f64>]) {
        let r = 0.3 * q[1].cos() + 0.2 * (q[1] + q[2]).cos();
        let dr1 = -0.3 * q[1].sin() - 0.2 * (q[1] + q[2]).sin();
        let dr2 = -0.2 * (q[1] + q[2]).sin();
        let dz1 = 0.3 * q[1].cos() + 0.2 * (q[1] + q[2]).cos();
        let dz2 = 0.2 * (q[1] + q[2]).cos();
        let (c, s) = (q[0].cos(), q[0].sin());
        // Rows x, y, z of the Jacobian: [-r s, dr1 c, dr2 c], [r c, dr1 s, dr2 s], [0, dz1, dz2].
        columns[0] = Vector3::new(-r * s, r * c, 0.0);
        columns[1] = Vector3::new(dr1 * c, dr1 * s, dz1);
        columns[2] = Vector3::new(dr2 * c, dr2 * s, dz2);
    }
}

fn adapters() -> Vec<(ActionAdapter, usize)> {
    let gripper = |index| {
        Some(GripperChannel {
            index,
            closed: 1.0,
            open: -1.0,
        })
    };
    vec![
        (
            ActionAdapter::EeDelta(EeDelta {
                start: Vector3::new(0.1, 0.0, 0.2),
                scale: 0.01,
                gripper: gripper(6),
            }),
            7,
        ),
        (
            ActionAdapter::EeAbsolute(EeAbsolute {
                gripper: gripper(3),
            }),
            4,
        ),
        (ActionAdapter::EeAbsolute(EeAbsolute { gripper: None }), 3),
        (
            ActionAdapter::JointPositions(JointPositions {
                kinematics: Box::new(ToyArm),
                gripper: gripper(3),
            }),
            4,
        ),
    ]
}

fn constraint(with_gripper: bool) -> Constraint {
    let target = Vector3::new(0.2, 0.1, 0.15);
    let mut terms = vec![
        Term::new(TermKind::Reach { target }, Steps::Last),
        Term::new(
            TermKind::ViaPoint {
                target: Vector3::new(0.0, 0.2, 0.3),
                radius_m: 0.02,
            },
            Steps::All,
        )
        .weighted(0.5),
        Term::new(TermKind::KeepAbove { height_m: 0.25 }, Steps::First(3)),
        Term::new(
            TermKind::Avoid {
                center: Vector3::new(0.15, 0.0, 0.2),
                radius_m: 0.3,
            },
            Steps::All,
        ),
    ];
    if with_gripper {
        terms.push(
            Term::new(
                TermKind::Gripper(GripperState::Closed),
                Steps::Range { start: 1, end: 4 },
            )
            .weighted(2.0),
        );
    }
    Constraint::of(terms)
}

proptest! {
    #[test]
    fn chained_gradient_matches_finite_differences(
        values in proptest::collection::vec(-1.0..1.0f64, 6 * 7),
        which in 0usize..4,
    ) {
        let mut all = adapters();
        let (adapter, dim) = all.swap_remove(which);
        let horizon = 6;
        let x = &values[..horizon * dim];
        let c = constraint(adapter.min_dim() > adapter.position_columns().end);
        let r = |v: &[f64]| {
            let chunk = ChunkView::new(v, horizon, dim).expect("sizes");
            c.value(&adapter.trajectory(chunk), None).expect("valid")
        };
        let chunk = ChunkView::new(x, horizon, dim).expect("sizes");
        let eval = c.evaluate(&adapter.trajectory(chunk), None).expect("valid");
        let mut analytic = vec![0.0; x.len()];
        adapter.pull_back(chunk, &eval.grad, &mut analytic);
        assert_close(&analytic, &numeric_grad(x, 1e-6, r), 1e-4);
    }
}

#[test]
fn ee_delta_is_start_plus_scaled_cumsum() {
    let adapter = ActionAdapter::EeDelta(EeDelta {
        start: Vector3::new(1.0, 2.0, 3.0),
        scale: 0.01,
        gripper: None,
    });
    let chunk = [1.0f32, 0.0, 0.0, 2.0, 1.0, -1.0];
    let traj = adapter.trajectory(ChunkView::new(&chunk, 2, 3).expect("sizes"));
    assert!((traj.ee[0] - Vector3::new(1.01, 2.0, 3.0)).norm() < 1e-7);
    assert!((traj.ee[1] - Vector3::new(1.03, 2.01, 2.99)).norm() < 1e-7);
    assert!(traj.gripper.is_empty());
}

#[test]
fn gripper_channel_maps_to_opening() {
    // LIBERO: -1 open, +1 closed.
    let adapter = ActionAdapter::EeAbsolute(EeAbsolute {
        gripper: Some(GripperChannel {
            index: 3,
            closed: 1.0,
            open: -1.0,
        }),
    });
    let chunk = [0.0f32, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0];
    let traj = adapter.trajectory(ChunkView::new(&chunk, 2, 4).expect("sizes"));
    assert_eq!(traj.gripper, vec![1.0, 0.0]);
}

#[test]
fn chunk_view_checks_sizes() {
    assert!(ChunkView::new(&[0.0f64; 5], 2, 3).is_none());
}
