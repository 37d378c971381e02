//! The adaptive guidance scale of eq. 9:
//! lambda_t = lambda_0 / (1 + exp(beta (p_t - p_mid))), p_t = clip(1 - c_t / c_{t_rho}, 0, 1),
//! where c_t = -R_t is the constraint residual at control step t and c_{t_rho} the residual when
//! the active stage was entered. Guidance is strong while the residual is large and fades as the
//! policy closes in on the interaction region.

/// Parameters of eq. 9.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveSchedule {
    /// Base scale lambda_0.
    pub lambda0: f64,
    /// Decay rate beta.
    pub beta: f64,
    /// Progress at which the scale halves.
    pub p_mid: f64,
}

/// Per-episode state of the schedule: the residual at the active stage's entry.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ScheduleState {
    stage: Option<u32>,
    residual_at_entry: f64,
}

impl AdaptiveSchedule {
    /// lambda_t for progress p in 0..1.
    pub fn scale(&self, progress: f64) -> f64 {
        self.lambda0 / (1.0 + (self.beta * (progress - self.p_mid)).exp())
    }
}

impl ScheduleState {
    /// lambda_t for the active `stage` with residual `residual` (c_t = -R_t >= 0). The first call
    /// for a stage records c_{t_rho}.
    pub fn lambda(&mut self, schedule: &AdaptiveSchedule, stage: u32, residual: f64) -> f64 {
        let residual = residual.max(0.0);
        if self.stage != Some(stage) {
            self.stage = Some(stage);
            self.residual_at_entry = residual;
        }
        schedule.scale(self.progress(residual))
    }

    /// p_t = clip(1 - c_t / c_{t_rho}, 0, 1); a stage entered already satisfied counts as done.
    pub fn progress(&self, residual: f64) -> f64 {
        if self.residual_at_entry <= 0.0 || !residual.is_finite() {
            return 1.0;
        }
        (1.0 - residual / self.residual_at_entry).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: AdaptiveSchedule = AdaptiveSchedule {
        lambda0: 2.0,
        beta: 10.0,
        p_mid: 0.5,
    };

    #[test]
    fn scale_halves_at_midpoint_and_decays() {
        assert!((S.scale(0.5) - 1.0).abs() < 1e-12);
        assert!(S.scale(0.0) > 1.9 && S.scale(1.0) < 0.1);
    }

    #[test]
    fn progress_is_measured_from_stage_entry() {
        let mut state = ScheduleState::default();
        let first = state.lambda(&S, 0, 4.0);
        assert!((state.progress(4.0)).abs() < 1e-12);
        let later = state.lambda(&S, 0, 1.0);
        assert!((state.progress(1.0) - 0.75).abs() < 1e-12);
        assert!(later < first);
        // Residual growing past the entry value clips at p = 0.
        assert_eq!(state.progress(9.0), 0.0);
        // A new stage resets the reference.
        let fresh = state.lambda(&S, 1, 1.0);
        assert!((fresh - first).abs() < 1e-12);
    }

    #[test]
    fn stage_entered_satisfied_gets_little_guidance() {
        let mut state = ScheduleState::default();
        assert!((state.lambda(&S, 3, 0.0) - S.scale(1.0)).abs() < 1e-12);
    }
}
