//! The safety envelope every chunk passes before a robot sees it, whatever the program or the
//! policy said: NaN/Inf anywhere -> hold the current position for the whole chunk; otherwise each
//! command is clamped into the joint limits, then each step's move from the previous command
//! (the first from the current position) is clamped to the maximum step per control period.

/// Limits over absolute position commands, one entry per action column.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyEnvelope {
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// Largest move of each column in one control period.
    pub max_step: Vec<f64>,
}

/// What the envelope did to a chunk.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Every command was inside the envelope.
    Passed,
    /// Some commands were clamped (count of numbers changed).
    Clamped { changed: usize },
    /// The chunk was replaced by the current position, held.
    Held { reason: HoldReason },
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HoldReason {
    #[error("step {step}, column {column}: the command is not a finite number")]
    NotFinite { step: usize, column: usize },
    #[error("the chunk has {got} numbers, not a multiple of the {dim} action columns")]
    Shape { got: usize, dim: usize },
    #[error("the current position is not finite or has {got} numbers, expected {dim}")]
    Current { got: usize, dim: usize },
}

/// The chunk the robot may execute and what the envelope did.
#[derive(Debug, Clone, PartialEq)]
pub struct Enveloped {
    pub chunk: Vec<f64>,
    pub verdict: Verdict,
}

impl SafetyEnvelope {
    /// The SO-101's joint limits (five joints, then the jaw) and hymes-so101's per-entry step
    /// limits (the jaw moves faster than the arm joints, as in the arena).
    pub fn so101() -> Self {
        let mut lower: Vec<f64> = hymes_so101::JOINT_LIMITS_RAD.iter().map(|l| l.0).collect();
        let mut upper: Vec<f64> = hymes_so101::JOINT_LIMITS_RAD.iter().map(|l| l.1).collect();
        lower.push(hymes_so101::GRIPPER_JAW_LIMITS_RAD.0);
        upper.push(hymes_so101::GRIPPER_JAW_LIMITS_RAD.1);
        let max_step = hymes_so101::MAX_ACTION_STEP_RAD.to_vec();
        Self {
            lower,
            upper,
            max_step,
        }
    }

    pub fn dim(&self) -> usize {
        self.lower.len()
    }

    /// Applies the envelope to a row-major chunk of absolute commands, starting from `current`.
    /// When `current` itself is unusable, there is nothing safe to hold: the chunk is emptied.
    pub fn apply(&self, current: &[f64], chunk: &[f64]) -> Enveloped {
        let dim = self.dim();
        let hold = |reason, current: &[f64], rows: usize| Enveloped {
            chunk: current
                .iter()
                .copied()
                .cycle()
                .take(rows * current.len())
                .collect(),
            verdict: Verdict::Held { reason },
        };
        if current.len() != dim || current.iter().any(|c| !c.is_finite()) {
            return Enveloped {
                chunk: Vec::new(),
                verdict: Verdict::Held {
                    reason: HoldReason::Current {
                        got: current.len(),
                        dim,
                    },
                },
            };
        }
        if dim == 0 || !chunk.len().is_multiple_of(dim) {
            return hold(
                HoldReason::Shape {
                    got: chunk.len(),
                    dim,
                },
                current,
                1,
            );
        }
        let rows = chunk.len() / dim;
        if let Some(i) = chunk.iter().position(|v| !v.is_finite()) {
            return hold(
                HoldReason::NotFinite {
                    step: i / dim,
                    column: i % dim,
                },
                current,
                rows,
            );
        }
        let mut out = Vec::with_capacity(chunk.len());
        let mut changed = 0;
        for t in 0..rows {
            for k in 0..dim {
                let previous = if t == 0 {
                    current[k]
                } else {
                    out[(t - 1) * dim + k]
                };
                let wanted = chunk[t * dim + k];
                let limited = wanted.clamp(self.lower[k], self.upper[k]);
                let stepped =
                    limited.clamp(previous - self.max_step[k], previous + self.max_step[k]);
                if stepped != wanted {
                    changed += 1;
                }
                out.push(stepped);
            }
        }
        let verdict = if changed == 0 {
            Verdict::Passed
        } else {
            Verdict::Clamped { changed }
        };
        Enveloped {
            chunk: out,
            verdict,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn envelope() -> SafetyEnvelope {
        SafetyEnvelope {
            lower: vec![-1.0, 0.0],
            upper: vec![1.0, 2.0],
            max_step: vec![0.1, 0.5],
        }
    }

    #[test]
    fn inside_chunk_passes_unchanged() {
        let out = envelope().apply(&[0.0, 1.0], &[0.05, 1.2, 0.1, 1.4]);
        assert_eq!(out.verdict, Verdict::Passed);
        assert_eq!(out.chunk, vec![0.05, 1.2, 0.1, 1.4]);
    }

    #[test]
    fn limits_then_step_are_clamped() {
        // Column 0 wants 5 (limit 1, step 0.1 from 0.95); column 1 wants -3 (limit 0, step 0.5 from 1).
        let out = envelope().apply(&[0.95, 1.0], &[5.0, -3.0, 5.0, -3.0]);
        assert_eq!(out.verdict, Verdict::Clamped { changed: 4 });
        assert_eq!(out.chunk, vec![1.0, 0.5, 1.0, 0.0]);
    }

    #[test]
    fn nan_or_inf_holds_position() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let out = envelope().apply(&[0.2, 0.3], &[0.2, 0.3, 0.2, bad, 0.2, 0.3]);
            assert_eq!(
                out.verdict,
                Verdict::Held {
                    reason: HoldReason::NotFinite { step: 1, column: 1 }
                }
            );
            assert_eq!(out.chunk, vec![0.2, 0.3, 0.2, 0.3, 0.2, 0.3]);
        }
    }

    #[test]
    fn malformed_chunk_holds_position() {
        let out = envelope().apply(&[0.2, 0.3], &[0.2, 0.3, 0.2]);
        assert_eq!(
            out.verdict,
            Verdict::Held {
                reason: HoldReason::Shape { got: 3, dim: 2 }
            }
        );
        assert_eq!(out.chunk, vec![0.2, 0.3]);
        let out = envelope().apply(&[f64::NAN, 0.3], &[0.2, 0.3]);
        assert!(matches!(
            out.verdict,
            Verdict::Held {
                reason: HoldReason::Current { .. }
            }
        ));
        assert!(out.chunk.is_empty());
    }

    #[test]
    fn so101_envelope_uses_hymes_so101_limits() {
        let env = SafetyEnvelope::so101();
        assert_eq!(env.dim(), 6);
        let home: Vec<f64> = hymes_so101::HOME_RAD.iter().copied().chain([0.5]).collect();
        let far: Vec<f64> = home.iter().map(|v| v + 1.0).collect();
        let out = env.apply(&home, &far);
        for ((o, h), step) in out
            .chunk
            .iter()
            .zip(&home)
            .zip(hymes_so101::MAX_ACTION_STEP_RAD)
        {
            assert!((o - h - step).abs() < 1e-12);
        }
        // The jaw's step is its own, larger one.
        assert!((out.chunk[5] - home[5] - hymes_so101::MAX_GRIPPER_STEP_RAD).abs() < 1e-12);
    }
}
