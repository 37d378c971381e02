//! Damped-least-squares inverse kinematics of the tool centre point.
//!
//! Each iteration solves `dq = J^T (J J^T + lambda^2 I)^-1 e` for the task error `e` and clamps the
//! result into the joint limits. The task is the TCP position (3 rows); with `tool_down` it also asks
//! the approach axis to point straight down (2 more rows: the approach's x and y components should
//! be 0), which is how the arena's experts grasp from above. With `lock_wrist_roll` the roll joint
//! keeps its seed value (the arena turns it to pour).

use nalgebra::{DMatrix, DVector, Matrix1x5, Vector3};

use crate::{
    Joints,
    description::ARM_JOINTS,
    kinematics::{approach_jacobian, tcp_jacobian, tcp_position},
    limits::clamp_joints,
};

/// Settings of [`ik`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions {
    pub max_iterations: usize,
    /// lambda in metres: larger is steadier near singularities, slower to converge.
    pub damping: f64,
    /// Stop when the position error is below this, metres (and the approach error below it, rad).
    pub tolerance_m: f64,
    /// Constraint on the approach direction, or `None` for position only.
    pub approach: Option<Approach>,
    pub lock_wrist_roll: bool,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            damping: 0.01,
            tolerance_m: 1e-5,
            approach: Some(Approach::Down),
            lock_wrist_roll: true,
        }
    }
}

/// How the tool's approach axis should point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Approach {
    /// Straight down.
    Down,
    /// Tilted from straight down by this angle, radians, in whatever vertical plane the arm is in.
    Tilted { from_vertical_rad: f64 },
}

impl Approach {
    fn rows(&self) -> usize {
        match self {
            Approach::Down => 2,
            Approach::Tilted { .. } => 1,
        }
    }

    /// Residual (desired minus actual) and its Jacobian rows, unweighted.
    fn residual(&self, q: &Joints) -> (Vec<f64>, Vec<Matrix1x5<f64>>) {
        let (a, aj) = approach_jacobian(q);
        match self {
            Approach::Down => (vec![-a.x, -a.y], vec![aj.row(0).into(), aj.row(1).into()]),
            Approach::Tilted { from_vertical_rad } => {
                (vec![-from_vertical_rad.cos() - a.z], vec![aj.row(2).into()])
            }
        }
    }
}

/// What [`ik`] found: the best joints it reached and how far they are from the target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    pub joints_rad: Joints,
    /// Remaining TCP position error, metres.
    pub error_m: f64,
    pub iterations: usize,
    /// Whether the errors fell below the tolerance.
    pub converged: bool,
}

/// Solve for joints that put the TCP at `target_m`, starting from `seed_rad`, within the limits.
pub fn ik(target_m: &Vector3<f64>, seed_rad: &Joints, options: &IkOptions) -> IkSolution {
    let rows = 3 + options.approach.map_or(0, |a| a.rows());
    let mut q = clamp_joints(seed_rad);
    let mut iterations = 0;
    let (mut pos_err, mut ang_err) = errors(&q, target_m, options);
    while iterations < options.max_iterations
        && !(pos_err.norm() < options.tolerance_m && ang_err < options.tolerance_m)
    {
        let mut j = DMatrix::<f64>::zeros(rows, ARM_JOINTS);
        let mut e = DVector::<f64>::zeros(rows);
        j.view_mut((0, 0), (3, ARM_JOINTS))
            .copy_from(&tcp_jacobian(&q));
        e.rows_mut(0, 3).copy_from(&pos_err);
        if let Some(approach) = options.approach {
            let (res, jac) = approach.residual(&q);
            for (k, (r, row)) in res.iter().zip(jac.iter()).enumerate() {
                j.row_mut(3 + k).copy_from(&(row * APPROACH_WEIGHT_M));
                e[3 + k] = r * APPROACH_WEIGHT_M;
            }
        }
        if options.lock_wrist_roll {
            j.column_mut(ARM_JOINTS - 1).fill(0.0);
        }
        let jjt = &j * j.transpose() + DMatrix::identity(rows, rows) * options.damping.powi(2);
        let Some(step) = jjt.cholesky().map(|c| j.transpose() * c.solve(&e)) else {
            break;
        };
        let mut next = q;
        for (v, d) in next.iter_mut().zip(step.iter()) {
            *v += d.clamp(-0.3, 0.3);
        }
        q = clamp_joints(&next);
        (pos_err, ang_err) = errors(&q, target_m, options);
        iterations += 1;
    }
    let error_m = pos_err.norm();
    IkSolution {
        joints_rad: q,
        error_m,
        iterations,
        converged: error_m < options.tolerance_m && ang_err < options.tolerance_m,
    }
}

/// Metres of position error that one radian of approach error weighs as.
const APPROACH_WEIGHT_M: f64 = 0.05;

fn errors(q: &Joints, target: &Vector3<f64>, options: &IkOptions) -> (Vector3<f64>, f64) {
    let pos = target - tcp_position(q);
    let ang = match options.approach {
        Some(approach) => approach
            .residual(q)
            .0
            .iter()
            .map(|r| r * r)
            .sum::<f64>()
            .sqrt(),
        None => 0.0,
    };
    (pos, ang)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{kinematics::tcp_approach, limits::HOME_RAD};

    fn tilted(tilt: f64) -> IkOptions {
        IkOptions {
            approach: Some(Approach::Tilted {
                from_vertical_rad: tilt,
            }),
            ..IkOptions::default()
        }
    }

    #[test]
    fn reaches_table_points_with_the_tool_down() {
        for target in [
            [0.2, 0.0, 0.05],
            [0.25, 0.1, 0.03],
            [0.18, -0.12, 0.0],
            [0.28, 0.0, 0.0],
        ] {
            let target = Vector3::from(target);
            let sol = ik(&target, &HOME_RAD, &IkOptions::default());
            assert!(sol.converged, "{target}: {sol:?}");
            assert!((tcp_position(&sol.joints_rad) - target).norm() < 1e-4);
            assert!(tcp_approach(&sol.joints_rad).z < -0.999);
            assert_eq!(sol.joints_rad[4], HOME_RAD[4], "roll locked");
        }
        // higher up the tool must tilt outward
        let high = Vector3::new(0.22, 0.05, 0.15);
        assert!(!ik(&high, &HOME_RAD, &IkOptions::default()).converged);
        let sol = ik(&high, &HOME_RAD, &tilted(0.7));
        assert!(sol.converged, "{sol:?}");
    }

    #[test]
    fn unreachable_target_reports_its_error() {
        let sol = ik(
            &Vector3::new(2.0, 0.0, 0.0),
            &HOME_RAD,
            &IkOptions::default(),
        );
        assert!(!sol.converged);
        assert!(sol.error_m > 1.0);
    }

    #[test]
    fn position_only_ik_without_locks() {
        let options = IkOptions {
            approach: None,
            lock_wrist_roll: false,
            ..IkOptions::default()
        };
        let target = Vector3::new(0.22, 0.05, 0.12);
        let sol = ik(&target, &[0.0; 5], &options);
        assert!(sol.converged, "{sol:?}");
    }
}
