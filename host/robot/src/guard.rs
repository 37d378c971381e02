//! The last check before a row reaches the servos: each target within reach of where the arm
//! is now (LeRobot's `max_relative_target`).
//!
//! The loop's safety envelope (hymes-policy, the same as the arena's) already keeps a chunk in
//! the joint limits and limits each row's step from the row before. This guard compares with the
//! *measured* position instead: a target up to `max_relative_rad` away passes, one further (up to
//! `refuse_above_rad`) is clamped to that reach, and a jump beyond that, or a non-finite or
//! mis-sized row, is refused: nothing is sent and the arm holds. The jaw moves faster than the
//! arm joints (the envelope's 0.15 rad a row against 0.05), so its reach and refusal are scaled
//! by the same factor, 3.

use hymes_so101::{ARM_JOINTS, Action, MAX_GRIPPER_STEP_RAD, MAX_STEP_RAD};

/// The guard's reach, radians per row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Guard {
    /// Largest move from the measured position a row may ask of an arm joint (clamped beyond;
    /// the jaw's is scaled, see the module docs).
    pub max_relative_rad: f64,
    /// A row asking more than this of an arm joint is refused (the jaw's is scaled).
    pub refuse_above_rad: f64,
}

impl Default for Guard {
    /// 0.1 rad a row (twice the envelope's 0.05 rad step, so the envelope's own motion passes
    /// with room for tracking lag); a jump of more than 0.5 rad is refused.
    fn default() -> Self {
        Guard {
            max_relative_rad: 0.1,
            refuse_above_rad: 0.5,
        }
    }
}

/// What the guard made of a row.
#[derive(Debug, Clone, PartialEq)]
pub enum Guarded {
    Passed(Action),
    /// Some targets were pulled in to the reach; `joints` says which.
    Clamped {
        action: Action,
        joints: Vec<usize>,
    },
    /// Nothing is sent.
    Refused(String),
}

impl Guard {
    /// `row` (five joints then the jaw, radians) against the measured `current`.
    pub fn check(&self, current: &Action, row: &[f64]) -> Guarded {
        if row.len() != ARM_JOINTS + 1 {
            return Guarded::Refused(format!(
                "a row of {} numbers, expected {}",
                row.len(),
                ARM_JOINTS + 1
            ));
        }
        let mut action = *current;
        let mut joints = Vec::new();
        for (i, (&target, &now)) in row.iter().zip(current).enumerate() {
            let scale = if i < ARM_JOINTS {
                1.0
            } else {
                MAX_GRIPPER_STEP_RAD / MAX_STEP_RAD
            };
            let (reach, refuse) = (scale * self.max_relative_rad, scale * self.refuse_above_rad);
            if !target.is_finite() {
                return Guarded::Refused(format!("motor {i}: the target is not a finite number"));
            }
            let delta = target - now;
            if delta.abs() > refuse {
                return Guarded::Refused(format!(
                    "motor {i}: a jump of {delta:.3} rad from {now:.3} (more than {refuse} rad)"
                ));
            }
            action[i] = if delta.abs() > reach {
                joints.push(i);
                now + reach.copysign(delta)
            } else {
                target
            };
        }
        if joints.is_empty() {
            Guarded::Passed(action)
        } else {
            Guarded::Clamped { action, joints }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_moves_pass_larger_ones_are_clamped_and_jumps_refused() {
        let g = Guard::default();
        let now = [0.0, -1.0, 0.5, 1.2, 0.0, 0.3];
        let near = [0.05, -1.02, 0.5, 1.2, 0.0, 0.35];
        assert_eq!(g.check(&now, &near), Guarded::Passed(near));
        let far = [0.3, -1.0, 0.5, 1.2, 0.0, 0.3];
        match g.check(&now, &far) {
            Guarded::Clamped { action, joints } => {
                assert_eq!(joints, [0]);
                assert!((action[0] - 0.1).abs() < 1e-12);
            }
            other => panic!("{other:?}"),
        }
        // The jaw's reach is three times an arm joint's.
        let jaw = [0.0, -1.0, 0.5, 1.2, 0.0, 0.55];
        assert_eq!(g.check(&now, &jaw), Guarded::Passed(jaw));
        let jump = [0.0, -1.0, 0.5, 1.2, 1.5, 0.3];
        assert!(matches!(g.check(&now, &jump), Guarded::Refused(r) if r.contains("motor 4")));
        assert!(matches!(
            g.check(&now, &[0.0, f64::NAN, 0.5, 1.2, 0.0, 0.3]),
            Guarded::Refused(_)
        ));
        assert!(matches!(g.check(&now, &[0.0; 5]), Guarded::Refused(_)));
    }
}
