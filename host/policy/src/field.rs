//! The velocity field v(x, time, context) a flow-matching policy integrates, and the two time
//! conventions of the field.
//!
//! | convention | noise at | data at | network predicts | Euler step |
//! |---|---|---|---|---|
//! | [`TimeConvention::NoiseAtZero`] (the paper, eq. 2) | tau = 0 | tau = 1 | v = a - eps | x += v / N |
//! | [`TimeConvention::NoiseAtOne`] (openpi, LeRobot) | t = 1 | t = 0 | u = eps - a | x -= u / N |

/// Where the noise end of the flow is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TimeConvention {
    /// The paper's: tau = 0 noise -> 1 data, x_tau = (1 - tau) eps + tau a, v = a - eps.
    NoiseAtZero,
    /// openpi's and LeRobot's: t = 1 noise -> 0 data, x_t = t eps + (1 - t) a, u = eps - a, dt < 0.
    NoiseAtOne,
}

impl TimeConvention {
    /// The time of Euler step `k` of `steps` and the signed step dt.
    pub fn step(self, k: usize, steps: usize) -> (f32, f32) {
        let h = 1.0 / steps as f32;
        match self {
            TimeConvention::NoiseAtZero => (k as f32 * h, h),
            TimeConvention::NoiseAtOne => (1.0 - k as f32 * h, -h),
        }
    }

    /// The noisy chunk at `time` between `noise` and clean `action` (the training interpolant).
    pub fn interpolate(self, time: f32, noise: f32, action: f32) -> f32 {
        match self {
            TimeConvention::NoiseAtZero => (1.0 - time) * noise + time * action,
            TimeConvention::NoiseAtOne => time * noise + (1.0 - time) * action,
        }
    }

    /// The velocity target at a training sample.
    pub fn target(self, noise: f32, action: f32) -> f32 {
        match self {
            TimeConvention::NoiseAtZero => action - noise,
            TimeConvention::NoiseAtOne => noise - action,
        }
    }
}

/// Why a velocity-field call failed.
#[derive(Debug, thiserror::Error)]
pub enum FieldError {
    #[error("{what}: expected {expected} numbers, got {got}")]
    Shape {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("velocity field backend: {0}")]
    Backend(String),
    /// A remote policy's server failed (unreachable, closed, timed out, answered an error or
    /// nonsense): the episodes it served end, the run goes on.
    #[error("policy server: {0}")]
    Remote(String),
}

/// A batched velocity field: `x` is batch x horizon x action_dim, `time` one number per episode,
/// `context` batch x context_dim (what the encoder made of the observation); `out` is shaped as `x`.
pub trait VelocityField {
    fn horizon(&self) -> usize;
    fn action_dim(&self) -> usize;
    fn context_dim(&self) -> usize;
    fn velocity(
        &mut self,
        x: &[f32],
        time: &[f32],
        context: &[f32],
        out: &mut [f32],
    ) -> Result<(), FieldError>;
}

/// Checks a batched call's buffer sizes; returns the batch size.
pub fn check_shapes(
    field: &dyn VelocityField,
    x: &[f32],
    time: &[f32],
    context: &[f32],
    out: &[f32],
) -> Result<usize, FieldError> {
    let batch = time.len();
    let chunk = field.horizon() * field.action_dim();
    let expect = |what, expected: usize, got: usize| {
        if expected == got {
            Ok(())
        } else {
            Err(FieldError::Shape {
                what,
                expected,
                got,
            })
        }
    };
    expect("x", batch * chunk, x.len())?;
    expect("context", batch * field.context_dim(), context.len())?;
    expect("out", batch * chunk, out.len())?;
    Ok(batch)
}
