use nalgebra::Vector3;
use proptest::prelude::*;

use super::*;
use crate::testing::{assert_close, numeric_grad};

fn pack(t: &Trajectory) -> Vec<f64> {
    let mut v: Vec<f64> = t.ee.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    v.extend(&t.gripper);
    v
}

fn unpack(v: &[f64], horizon: usize) -> Trajectory {
    Trajectory {
        ee: (0..horizon)
            .map(|t| Vector3::new(v[3 * t], v[3 * t + 1], v[3 * t + 2]))
            .collect(),
        gripper: v[3 * horizon..].to_vec(),
    }
}

fn pack_grad(g: &TrajectoryGrad) -> Vec<f64> {
    let mut v: Vec<f64> = g.ee.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    v.extend(&g.gripper);
    v
}

fn point() -> impl Strategy<Value = Vector3<f64>> {
    (-0.5..0.5f64, -0.5..0.5f64, 0.0..0.5f64).prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

fn steps() -> impl Strategy<Value = Steps> {
    prop_oneof![
        Just(Steps::All),
        Just(Steps::Last),
        (0u32..8).prop_map(Steps::First),
        (0u32..8, 0u32..8).prop_map(|(a, b)| Steps::Range {
            start: a.min(b),
            end: a.max(b)
        }),
    ]
}

fn term() -> impl Strategy<Value = Term> {
    let kind = prop_oneof![
        point().prop_map(|target| TermKind::Reach { target }),
        (point(), 0.0..0.2f64)
            .prop_map(|(target, radius_m)| TermKind::ViaPoint { target, radius_m }),
        (0.0..0.4f64).prop_map(|height_m| TermKind::KeepAbove { height_m }),
        (point(), 0.0..0.6f64).prop_map(|(center, radius_m)| TermKind::Avoid { center, radius_m }),
        prop_oneof![Just(GripperState::Open), Just(GripperState::Closed)]
            .prop_map(TermKind::Gripper),
    ];
    (kind, 0.0..3.0f64, steps()).prop_map(|(kind, weight, steps)| Term {
        kind,
        weight,
        steps,
    })
}

fn trajectory(horizon: usize) -> impl Strategy<Value = Trajectory> {
    (
        proptest::collection::vec(point(), horizon),
        proptest::collection::vec(0.0..1.0f64, horizon),
    )
        .prop_map(|(ee, gripper)| Trajectory { ee, gripper })
}

proptest! {
    #[test]
    fn gradient_matches_finite_differences(
        terms in proptest::collection::vec(term(), 1..5),
        traj in (1usize..8).prop_flat_map(trajectory),
    ) {
        let constraint = Constraint::of(terms);
        let horizon = traj.len();
        let analytic = constraint.evaluate(&traj, None).expect("valid constraint");
        let numeric = numeric_grad(&pack(&traj), 1e-6, |v| {
            constraint.value(&unpack(v, horizon), None).expect("valid constraint")
        });
        assert_close(&pack_grad(&analytic.grad), &numeric, 1e-4);
        prop_assert!(analytic.value <= 0.0);
    }
}

#[test]
fn reach_on_last_step_is_paper_eq7() {
    let target = Vector3::new(0.3, 0.1, 0.2);
    let traj = Trajectory {
        ee: vec![Vector3::zeros(), Vector3::new(0.3, 0.1, 0.0)],
        gripper: vec![],
    };
    let r = Constraint::of([Term::new(TermKind::Reach { target }, Steps::Last)])
        .evaluate(&traj, None)
        .expect("valid");
    assert!((r.value + 0.04).abs() < 1e-12);
    assert_eq!(r.grad.ee[0], Vector3::zeros());
    assert!((r.grad.ee[1] - Vector3::new(0.0, 0.0, 0.4)).norm() < 1e-12);
}

#[test]
fn via_point_inside_radius_is_satisfied() {
    let target = Vector3::new(0.0, 0.0, 0.1);
    let traj = Trajectory {
        ee: vec![Vector3::new(0.5, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.1)],
        gripper: vec![],
    };
    let r = Constraint::of([Term::new(
        TermKind::ViaPoint {
            target,
            radius_m: 0.05,
        },
        Steps::All,
    )])
    .evaluate(&traj, None)
    .expect("valid");
    assert_eq!(r.value, 0.0);
}

#[test]
fn steps_resolve_and_clamp() {
    assert_eq!(Steps::All.resolve(5), 0..5);
    assert_eq!(Steps::Last.resolve(5), 4..5);
    assert_eq!(Steps::Last.resolve(0), 0..0);
    assert_eq!(Steps::First(10).resolve(5), 0..5);
    assert_eq!(Steps::Range { start: 3, end: 9 }.resolve(5), 3..5);
    assert_eq!(Steps::Range { start: 7, end: 9 }.resolve(5), 5..5);
    assert_eq!(Steps::Range { start: 4, end: 2 }.resolve(5), 2..2);
}

#[test]
fn bad_numbers_are_typed_errors() {
    let traj = Trajectory {
        ee: vec![Vector3::zeros()],
        gripper: vec![],
    };
    let nan = Term::new(
        TermKind::Reach {
            target: Vector3::new(f64::NAN, 0.0, 0.0),
        },
        Steps::All,
    );
    assert_eq!(
        Constraint::of([nan]).evaluate(&traj, None),
        Err(ConstraintError::BadTarget { index: 0 })
    );
    let negative = Term::new(TermKind::KeepAbove { height_m: 0.1 }, Steps::All).weighted(-1.0);
    assert!(matches!(
        Constraint::of([negative]).evaluate(&traj, None),
        Err(ConstraintError::BadNumber {
            field: "weight",
            ..
        })
    ));
    let grip = Term::new(TermKind::Gripper(GripperState::Open), Steps::All);
    assert_eq!(
        Constraint::of([grip]).evaluate(&traj, None),
        Err(ConstraintError::NoGripper { index: 0 })
    );
}

fn custom(weight: f64) -> Constraint {
    Constraint {
        terms: vec![],
        custom: Some(CustomReward {
            key: "lift".into(),
            params: vec![2.0],
            weight,
        }),
    }
}

#[test]
fn custom_reward_is_weighted_and_added() {
    let traj = Trajectory {
        ee: vec![Vector3::new(0.0, 0.0, 0.3)],
        gripper: vec![0.5],
    };
    // R = k * z_0 with k from params.
    let mut provider = |key: &str, params: &[f64], t: &Trajectory| -> Result<RewardValue, String> {
        assert_eq!(key, "lift");
        Ok(RewardValue {
            value: params[0] * t.ee[0].z,
            grad: TrajectoryGrad {
                ee: vec![Vector3::new(0.0, 0.0, params[0])],
                gripper: vec![],
            },
        })
    };
    let r = custom(0.5)
        .evaluate(&traj, Some(&mut provider))
        .expect("valid");
    assert!((r.value - 0.3).abs() < 1e-12);
    assert_eq!(r.grad.ee[0], Vector3::new(0.0, 0.0, 1.0));
    assert_eq!(r.grad.gripper, vec![0.0]);
}

#[test]
fn custom_reward_failures_are_typed_errors() {
    let traj = Trajectory {
        ee: vec![Vector3::zeros(); 2],
        gripper: vec![],
    };
    assert!(matches!(
        custom(1.0).evaluate(&traj, None),
        Err(ConstraintError::NoProvider { .. })
    ));
    let mut short = |_: &str, _: &[f64], _: &Trajectory| -> Result<RewardValue, String> {
        Ok(RewardValue {
            value: 0.0,
            grad: TrajectoryGrad {
                ee: vec![Vector3::zeros()],
                gripper: vec![],
            },
        })
    };
    assert!(matches!(
        custom(1.0).evaluate(&traj, Some(&mut short)),
        Err(ConstraintError::CustomShape {
            field: "grad-ee",
            got: 1,
            expected: 2,
            ..
        })
    ));
    let mut nan = |_: &str, _: &[f64], _: &Trajectory| -> Result<RewardValue, String> {
        Ok(RewardValue {
            value: f64::NAN,
            grad: TrajectoryGrad {
                ee: vec![Vector3::zeros(); 2],
                gripper: vec![],
            },
        })
    };
    assert!(matches!(
        custom(1.0).evaluate(&traj, Some(&mut nan)),
        Err(ConstraintError::CustomNotFinite { .. })
    ));
    let mut failing = |_: &str, _: &[f64], _: &Trajectory| -> Result<RewardValue, String> {
        Err("trap".to_string())
    };
    assert_eq!(
        custom(1.0).evaluate(&traj, Some(&mut failing)),
        Err(ConstraintError::Custom {
            key: "lift".into(),
            message: "trap".into()
        })
    );
}
