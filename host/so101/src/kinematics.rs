//! Forward kinematics and the positional Jacobian of the tool centre point.
//!
//! A joint's world frame is the product of the fixed origins and joint rotations before it:
//! `T_i = T_{i-1} * Origin_i * Rz(q_i)`. The TCP is `T_5 * TCP_ORIGIN`. Every joint turns about its
//! frame's z axis, so column i of the positional Jacobian is `z_i x (p_tcp - p_i)` with `z_i` and
//! `p_i` the joint frame's axis and origin in the base frame.

use std::sync::LazyLock;

use nalgebra::{Isometry3, Matrix3x5, Point3, Translation3, UnitQuaternion, Vector3};

use crate::{
    Joints,
    description::{ARM_JOINTS, JOINT_ORIGINS, Origin, TCP_ORIGIN},
};

fn isometry(origin: &Origin) -> Isometry3<f64> {
    let [x, y, z] = origin.xyz_m;
    let [r, p, w] = origin.rpy_rad;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, w),
    )
}

static ORIGINS: LazyLock<[Isometry3<f64>; ARM_JOINTS]> =
    LazyLock::new(|| JOINT_ORIGINS.map(|o| isometry(&o)));
static TCP: LazyLock<Isometry3<f64>> = LazyLock::new(|| isometry(&TCP_ORIGIN));

/// World frames of the five joints (after their rotation) and the TCP frame last.
fn chain(q: &Joints) -> ([Isometry3<f64>; ARM_JOINTS], Isometry3<f64>) {
    let mut frames = [Isometry3::identity(); ARM_JOINTS];
    let mut t = Isometry3::identity();
    for i in 0..ARM_JOINTS {
        t = t * ORIGINS[i] * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[i]);
        frames[i] = t;
    }
    (frames, t * *TCP)
}

/// Pose of the tool centre point in the base frame.
pub fn tcp_pose(q: &Joints) -> Isometry3<f64> {
    chain(q).1
}

/// Position of the tool centre point in the base frame, metres.
pub fn tcp_position(q: &Joints) -> Vector3<f64> {
    tcp_pose(q).translation.vector
}

/// The tool's approach direction (the TCP frame's z axis, pointing out between the jaws), a unit
/// vector in the base frame.
pub fn tcp_approach(q: &Joints) -> Vector3<f64> {
    tcp_pose(q).rotation * Vector3::z()
}

/// Origins of the five joint frames, then the TCP: six points for drawing the arm, metres.
pub fn frame_positions(q: &Joints) -> [Point3<f64>; ARM_JOINTS + 1] {
    let (frames, tcp) = chain(q);
    let mut out = [Point3::origin(); ARM_JOINTS + 1];
    for (p, f) in out.iter_mut().zip(frames.iter()) {
        *p = Point3::from(f.translation.vector);
    }
    out[ARM_JOINTS] = Point3::from(tcp.translation.vector);
    out
}

/// The 3x5 positional Jacobian d p_tcp / d q, metres per radian.
pub fn tcp_jacobian(q: &Joints) -> Matrix3x5<f64> {
    let (frames, tcp) = chain(q);
    let p = tcp.translation.vector;
    let mut j = Matrix3x5::zeros();
    for (i, f) in frames.iter().enumerate() {
        let z = f.rotation * Vector3::z();
        j.set_column(i, &z.cross(&(p - f.translation.vector)));
    }
    j
}

/// The Jacobian of the approach direction: column i is `z_i x approach`.
pub(crate) fn approach_jacobian(q: &Joints) -> (Vector3<f64>, Matrix3x5<f64>) {
    let (frames, tcp) = chain(q);
    let a = tcp.rotation * Vector3::z();
    let mut j = Matrix3x5::zeros();
    for (i, f) in frames.iter().enumerate() {
        j.set_column(i, &(f.rotation * Vector3::z()).cross(&a));
    }
    (a, j)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::limits::HOME_RAD;

    fn finite_difference(q: &Joints, f: impl Fn(&Joints) -> Vector3<f64>) -> Matrix3x5<f64> {
        let h = 1e-6;
        let mut j = Matrix3x5::zeros();
        for i in 0..ARM_JOINTS {
            let (mut plus, mut minus) = (*q, *q);
            plus[i] += h;
            minus[i] -= h;
            j.set_column(i, &((f(&plus) - f(&minus)) / (2.0 * h)));
        }
        j
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        for q in [
            [0.0; 5],
            HOME_RAD,
            [0.7, -1.1, 1.3, -0.4, 2.0],
            [-1.5, 1.2, -1.4, 1.5, -2.5],
        ] {
            let analytic = tcp_jacobian(&q);
            let numeric = finite_difference(&q, tcp_position);
            assert!(
                (analytic - numeric).norm() < 1e-7,
                "q = {q:?}\n{analytic}\n{numeric}"
            );
            let (_, aj) = approach_jacobian(&q);
            let anumeric = finite_difference(&q, tcp_approach);
            assert!((aj - anumeric).norm() < 1e-7, "q = {q:?}");
        }
    }

    #[test]
    fn zero_pose_reaches_forward_and_pan_turns_about_vertical() {
        let p = tcp_position(&[0.0; 5]);
        // the arm's reach is about 0.4 m; any pose lies inside that sphere
        assert!(p.norm() < 0.5, "{p}");
        let turned = tcp_position(&[0.5, 0.0, 0.0, 0.0, 0.0]);
        let base = Vector3::new(0.038_835_3, 0.0, 0.0);
        // the pan axis is vertical through the shoulder: height and radius stay
        assert!((turned.z - p.z).abs() < 1e-6);
        assert!(((turned - base).xy().norm() - (p - base).xy().norm()).abs() < 1e-6);
    }

    #[test]
    fn home_holds_the_tool_above_the_table_pointing_down_and_out() {
        let a = tcp_approach(&HOME_RAD);
        let p = tcp_position(&HOME_RAD);
        assert!(a.z < -0.6 && a.x > 0.5, "approach {a}, tcp {p}");
        assert!((p - Vector3::new(0.2, 0.0, 0.14)).norm() < 0.01, "tcp {p}");
    }
}
