//! The real arm behind hymes-env's seams: [`RobotEnvironment`] (what it senses and does),
//! [`RobotSimulator`] (starts an episode on it) and [`NoGroundTruth`] (a real arm has no scorer).
//!
//! Each executed row goes guard -> one sync write of the goals -> wait for the control period ->
//! one sync read of the present positions, so rows run at a fixed rate (30 Hz by default, the
//! arena's) and the proprioception the loop reads is what the servos last reported (joints,
//! the end effector through hymes-so101's forward kinematics, the gripper opening).
//!
//! Safety, beside the loop's envelope:
//! - the [`Guard`] clamps a target beyond `max_relative_rad` of the measured position and refuses
//!   a jump (the arm holds);
//! - a bus fault (no answer, a damaged one after the retries) holds the arm at its last measured
//!   position (a sync write, which needs no answer) and ends the episode with the typed error
//!   ([`Environment::fault`]); nothing more executes;
//! - a [`Watchdog`] thread holds the arm when no row has executed for its timeout (the loop
//!   stalled: a slow policy, a hung server);
//! - a stop flag (Ctrl-C, set by the caller) holds the arm and ends the episode at the next row.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use hymes_env::{
    ActionSpace, CameraView, EnvError, Environment, Proprio, Scorer, Simulator, SimulatorEpisode,
    TaskSpec, VlmTruth,
};
use hymes_so101::{ARM_JOINTS, Action, gripper_opening, tcp_position};

use crate::arm::So101;
use crate::guard::{Guard, Guarded};
use crate::keypoints::KeypointSource;

/// The arm, shared by the episode, the watchdog and the caller (Ctrl-C, shutdown).
pub type SharedArm = Arc<Mutex<So101>>;

/// Locks the arm (a panicked holder leaves the arm usable: every operation is one transaction).
pub fn lock(arm: &SharedArm) -> MutexGuard<'_, So101> {
    arm.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Builds the policy's observation vector from what the robot senses (the policy's layout is the
/// policy's business: the arena policy's comes from hymes-arena).
pub type PolicyInput = fn(&Proprio, &CameraView) -> Vec<f32>;

/// How the robot runs.
#[derive(Debug, Clone, Copy)]
pub struct RobotConfig {
    /// Rows a second.
    pub control_hz: f64,
    pub guard: Guard,
    /// The watchdog holds the arm when no row executed for this long.
    pub watchdog: Duration,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            control_hz: 30.0,
            guard: Guard::default(),
            watchdog: Duration::from_millis(1000),
        }
    }
}

/// What happened on the arm over a run (all episodes).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RobotStats {
    pub rows: u64,
    pub clamped_rows: u64,
    pub refused_rows: u64,
    /// Times the watchdog held the arm.
    pub watchdog_holds: u64,
    pub faults: Vec<String>,
    pub last_refusal: Option<String>,
}

/// Holds the arm when nobody has executed a row for a while.
#[derive(Debug)]
pub struct Watchdog {
    epoch: Instant,
    last_pet_ms: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Watchdog {
    /// Watches `arm`: `timeout` after the last [`pet`](Watchdog::pet) it holds the arm once (and
    /// counts it in `stats`) until the next pet.
    pub fn start(arm: SharedArm, timeout: Duration, stats: Arc<Mutex<RobotStats>>) -> Watchdog {
        let epoch = Instant::now();
        let last_pet_ms = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (pet, halt) = (Arc::clone(&last_pet_ms), Arc::clone(&stop));
        let thread = std::thread::spawn(move || {
            let mut held_at = None;
            while !halt.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(10));
                let last = pet.load(Ordering::Relaxed);
                let now = epoch.elapsed().as_millis() as u64;
                if now.saturating_sub(last) > timeout.as_millis() as u64 && held_at != Some(last) {
                    held_at = Some(last);
                    // A bus that fails here will fail the next row too: that row reports it.
                    let _ = lock(&arm).hold();
                    stats
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner)
                        .watchdog_holds += 1;
                }
            }
        });
        Watchdog {
            epoch,
            last_pet_ms,
            stop,
            thread: Some(thread),
        }
    }

    /// The loop is alive: the countdown starts again (and a held arm may be held again later).
    pub fn pet(&self) {
        self.last_pet_ms
            .store(self.epoch.elapsed().as_millis() as u64, Ordering::Relaxed);
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One episode on the real arm.
pub struct RobotEnvironment {
    arm: SharedArm,
    keypoints: Arc<dyn KeypointSource>,
    policy_input: PolicyInput,
    config: RobotConfig,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<RobotStats>>,
    step: u32,
    step_limit: u32,
    started: Instant,
    next_tick: Instant,
    /// The position last measured, radians (action order).
    measured: Action,
    fault: Option<String>,
    watchdog: Watchdog,
}

impl std::fmt::Debug for RobotEnvironment {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotEnvironment")
            .field("step", &self.step)
            .field("fault", &self.fault)
            .finish_non_exhaustive()
    }
}

impl RobotEnvironment {
    fn record_fault(&mut self, what: String) {
        // Hold where the arm was last measured: a sync write needs no answer.
        let _ = lock(&self.arm).hold_last();
        self.stats_mut().faults.push(what.clone());
        self.fault = Some(what);
    }

    fn stats_mut(&self) -> MutexGuard<'_, RobotStats> {
        self.stats
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Waits for the next control tick (a late row starts the schedule again from now).
    fn wait_for_tick(&mut self) {
        let period = Duration::from_secs_f64(1.0 / self.config.control_hz.max(1.0));
        let now = Instant::now();
        if self.next_tick > now {
            std::thread::sleep(self.next_tick - now);
            self.next_tick += period;
        } else {
            self.next_tick = now + period;
        }
    }
}

impl Environment for RobotEnvironment {
    fn action_space(&self) -> ActionSpace {
        ActionSpace::So101JointPositions
    }

    fn step_index(&self) -> u32 {
        self.step
    }

    fn time_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    fn step_limit_reached(&self) -> bool {
        self.step >= self.step_limit || self.fault.is_some()
    }

    fn proprio(&self) -> Proprio {
        let q = &self.measured;
        Proprio {
            joints_rad: q[..ARM_JOINTS].to_vec(),
            ee_position_m: tcp_position(&[q[0], q[1], q[2], q[3], q[4]]).into(),
            gripper: gripper_opening(q[ARM_JOINTS]),
        }
    }

    fn hold(&self) -> Vec<f64> {
        self.measured.to_vec()
    }

    fn policy_input(&self) -> Vec<f32> {
        (self.policy_input)(&self.proprio(), &self.keypoints.view())
    }

    fn camera(&self) -> CameraView {
        self.keypoints.view()
    }

    fn frame_png(&self) -> Option<Vec<u8>> {
        None
    }

    fn fault(&self) -> Option<String> {
        self.fault.clone()
    }

    fn execute(&mut self, row: &[f64]) {
        if self.step_limit_reached() {
            return;
        }
        if self.stop.load(Ordering::Relaxed) {
            self.record_fault("interrupted (Ctrl-C): the arm holds".into());
            return;
        }
        let target = match self.config.guard.check(&self.measured, row) {
            Guarded::Passed(a) => Some(a),
            Guarded::Clamped { action, .. } => {
                self.stats_mut().clamped_rows += 1;
                Some(action)
            }
            Guarded::Refused(reason) => {
                let mut stats = self.stats_mut();
                stats.refused_rows += 1;
                stats.last_refusal = Some(reason);
                None
            }
        };
        let sent = match target {
            Some(a) => lock(&self.arm).command(&a),
            None => lock(&self.arm).hold_last(),
        };
        if let Err(e) = sent {
            self.record_fault(format!("bus fault sending goals: {e}"));
            return;
        }
        self.wait_for_tick();
        let measured = lock(&self.arm).read_action();
        match measured {
            Ok(a) => self.measured = a,
            Err(e) => {
                self.record_fault(format!("bus fault reading positions: {e}"));
                return;
            }
        }
        self.step += 1;
        self.stats_mut().rows += 1;
        self.watchdog.pet();
    }
}

impl Drop for RobotEnvironment {
    fn drop(&mut self) {
        // The episode is over: the arm stops where it is (torque stays on; the caller decides).
        let _ = lock(&self.arm).hold_last();
    }
}

/// A real arm has no ground truth: no stages, no goal predicate, nothing for a simulated VLM or
/// an expert. Reports of a robot run say so instead of quoting TSR or CSR.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoGroundTruth;

impl Scorer for NoGroundTruth {
    fn stages(&self) -> Vec<(String, bool)> {
        Vec::new()
    }
    fn csr(&self) -> f64 {
        0.0
    }
    fn goal_reached(&self) -> bool {
        false
    }
    fn vlm_truth(&self, _stage: &str) -> VlmTruth {
        VlmTruth::Unknown
    }
    fn expert(&mut self, _rows: usize) -> Option<Vec<f64>> {
        None
    }
}

/// Starts episodes on the one real arm (run them one at a time: one worker, batch 1).
pub struct RobotSimulator {
    pub arm: SharedArm,
    pub keypoints: Arc<dyn KeypointSource>,
    pub policy_input: PolicyInput,
    pub config: RobotConfig,
    /// Set it (Ctrl-C) to hold the arm and end the episode at the next row.
    pub stop: Arc<AtomicBool>,
    pub stats: Arc<Mutex<RobotStats>>,
}

impl std::fmt::Debug for RobotSimulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotSimulator")
            .field("keypoints", &self.keypoints.describe())
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl RobotSimulator {
    /// The episode's environment, typed (what [`Simulator::episode`] boxes): the arm is measured
    /// and held where it is before the first row.
    pub fn start(&self, task: &TaskSpec) -> Result<RobotEnvironment, EnvError> {
        let measured = {
            let mut arm = lock(&self.arm);
            arm.hold()
                .and_then(|_| arm.read_action())
                .map_err(|e| EnvError::Other(format!("the arm does not answer: {e}")))?
        };
        let watchdog = Watchdog::start(
            Arc::clone(&self.arm),
            self.config.watchdog,
            Arc::clone(&self.stats),
        );
        let now = Instant::now();
        Ok(RobotEnvironment {
            arm: Arc::clone(&self.arm),
            keypoints: Arc::clone(&self.keypoints),
            policy_input: self.policy_input,
            config: self.config,
            stop: Arc::clone(&self.stop),
            stats: Arc::clone(&self.stats),
            step: 0,
            step_limit: task.step_limit,
            started: now,
            next_tick: now,
            measured,
            fault: None,
            watchdog,
        })
    }

    pub fn stats(&self) -> RobotStats {
        self.stats
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }
}

impl Simulator for RobotSimulator {
    fn episode(&self, task: &TaskSpec, _seed: u64) -> Result<SimulatorEpisode, EnvError> {
        Ok(SimulatorEpisode {
            environment: Box::new(self.start(task)?),
            scorer: Box::new(NoGroundTruth),
        })
    }
}
