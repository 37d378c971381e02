//! What every remote call of this process cost: round trips as the client timed them, and the
//! model's own time as the server reports it (`model_ms`, VELOCITY_PROTOCOL.md). `hymes run`
//! reads them after a run to report the host's added cost per control step.

use std::sync::{Mutex, PoisonError};
use std::time::Duration;

/// The sums so far.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Totals {
    pub prefixes: u64,
    pub velocities: u64,
    /// Every request (prefix, velocity, sample, release).
    pub calls: u64,
    /// Send to reply read, all calls.
    pub round_trip: Duration,
    /// The server's own model time, summed over the replies that report it.
    pub model: Duration,
    /// Replies that reported `model_ms`.
    pub reported: u64,
    /// Replies that may report it (prefix, velocity, sample).
    pub timed: u64,
}

static TOTALS: Mutex<Totals> = Mutex::new(Totals {
    prefixes: 0,
    velocities: 0,
    calls: 0,
    round_trip: Duration::ZERO,
    model: Duration::ZERO,
    reported: 0,
    timed: 0,
});

pub(crate) fn add(what: &str, round_trip: Duration, model_ms: Option<f64>) {
    let mut t = TOTALS.lock().unwrap_or_else(PoisonError::into_inner);
    t.calls += 1;
    match what {
        "prefix" => t.prefixes += 1,
        "velocity" => t.velocities += 1,
        _ => {}
    }
    if matches!(what, "prefix" | "velocity" | "sample") {
        t.timed += 1;
    }
    t.round_trip += round_trip;
    if let Some(ms) = model_ms.filter(|ms| ms.is_finite() && *ms >= 0.0 && *ms < 1e9) {
        t.model += Duration::from_secs_f64(ms / 1e3);
        t.reported += 1;
    }
}

/// The sums since the process started.
pub fn totals() -> Totals {
    *TOTALS.lock().unwrap_or_else(PoisonError::into_inner)
}
