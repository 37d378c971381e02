//! Joint limits, the gripper opening and the velocity limit of position control.
//!
//! The gripper's jaw turns from `GRIPPER_JAW_LIMITS_RAD.0` (shut) to `.1` (wide open); the WIT
//! interface speaks of an opening in 0..1, the jaw range mapped linearly onto it.

use crate::{Action, Joints, description::ARM_JOINTS};

/// Lower and upper limit of each arm joint, radians.
pub const JOINT_LIMITS_RAD: [(f64, f64); ARM_JOINTS] = [
    (-1.91986, 1.91986),
    (-1.74533, 1.74533),
    (-1.69, 1.69),
    (-1.65806, 1.65806),
    (-2.74385, 2.84121),
];

/// The jaw joint's range, radians: (closed, open).
pub const GRIPPER_JAW_LIMITS_RAD: (f64, f64) = (-0.174533, 1.74533);

/// Largest change of an arm joint in one control step, radians. At the arena's 30 Hz control rate
/// this is 1.5 rad/s, a comfortable speed for STS3215 servos.
pub const MAX_STEP_RAD: f64 = 0.05;

/// Largest change of the gripper jaw in one control step, radians (shut to open in 13 steps).
pub const MAX_GRIPPER_STEP_RAD: f64 = 0.15;

/// The per-step limit of each action entry: five arm joints, then the jaw.
pub const MAX_ACTION_STEP_RAD: Action = [
    MAX_STEP_RAD,
    MAX_STEP_RAD,
    MAX_STEP_RAD,
    MAX_STEP_RAD,
    MAX_STEP_RAD,
    MAX_GRIPPER_STEP_RAD,
];

/// A resting pose: the TCP about 0.2 m ahead of the base and 0.14 m above the table, the tool
/// pointing down and out (tilted about 0.8 rad from vertical).
pub const HOME_RAD: Joints = [0.0, -1.17, 0.66, 1.28, 0.0];

/// Gripper opening in 0..1 (0 closed, 1 open) for a jaw angle; clamped into range.
pub fn gripper_opening(jaw_rad: f64) -> f64 {
    let (lo, hi) = GRIPPER_JAW_LIMITS_RAD;
    ((jaw_rad - lo) / (hi - lo)).clamp(0.0, 1.0)
}

/// The jaw angle for a gripper opening in 0..1; clamped into range.
pub fn jaw_rad_from_opening(opening: f64) -> f64 {
    let (lo, hi) = GRIPPER_JAW_LIMITS_RAD;
    lo + opening.clamp(0.0, 1.0) * (hi - lo)
}

/// Clamp arm joints into their limits.
pub fn clamp_joints(q: &Joints) -> Joints {
    let mut out = *q;
    for (v, (lo, hi)) in out.iter_mut().zip(JOINT_LIMITS_RAD) {
        *v = v.clamp(lo, hi);
    }
    out
}

/// The position a joint-position servo reaches in one step: the commanded action clamped into
/// the limits, then each entry's move from `current` clamped to `max_step_rad` (see
/// [`MAX_ACTION_STEP_RAD`]). A target within reach is reached exactly. Non-finite command entries
/// hold the current position.
pub fn limit_step(current: &Action, command: &Action, max_step_rad: &Action) -> Action {
    let mut out = *current;
    for i in 0..ARM_JOINTS + 1 {
        let (lo, hi) = if i < ARM_JOINTS {
            JOINT_LIMITS_RAD[i]
        } else {
            GRIPPER_JAW_LIMITS_RAD
        };
        let target = if command[i].is_finite() {
            command[i].clamp(lo, hi)
        } else {
            current[i]
        };
        let delta = target - current[i];
        out[i] = if delta.abs() <= max_step_rad[i] {
            target
        } else {
            current[i] + delta.signum() * max_step_rad[i]
        };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opening_maps_the_jaw_range_onto_unit_interval() {
        let (lo, hi) = GRIPPER_JAW_LIMITS_RAD;
        assert_eq!(gripper_opening(lo), 0.0);
        assert_eq!(gripper_opening(hi), 1.0);
        assert!((jaw_rad_from_opening(gripper_opening(0.3)) - 0.3).abs() < 1e-12);
        assert_eq!(gripper_opening(10.0), 1.0);
    }

    #[test]
    fn step_is_limited_and_clamped() {
        let current = [0.0; 6];
        let command = [1.0, -1.0, 0.01, 9.0, f64::NAN, 0.0];
        let next = limit_step(&current, &command, &[0.05; 6]);
        assert_eq!(next, [0.05, -0.05, 0.01, 0.05, 0.0, 0.0]);
        let exact = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
        let close = exact.map(|v| v - 0.049);
        assert_eq!(limit_step(&close, &exact, &MAX_ACTION_STEP_RAD), exact);
        let far = [0.0, 0.0, 0.0, 1.6, 0.0, 0.0];
        let mut q = current;
        for _ in 0..100 {
            q = limit_step(&q, &[0.0, 0.0, 0.0, 9.0, 0.0, 0.0], &MAX_ACTION_STEP_RAD);
        }
        assert_eq!(q[3], JOINT_LIMITS_RAD[3].1);
        assert!(far[3] < q[3]);
    }

    #[test]
    fn home_is_within_limits() {
        assert_eq!(clamp_joints(&HOME_RAD), HOME_RAD);
    }
}
