//! What the loop records: one [`RunMeta`] per run, then per episode an [`EpisodeMeta`], one
//! [`StepRecord`] per control step and an [`EpisodeOutcome`]. The trace writer turns these into
//! MCAP messages; replay reads them back. Everything here is plain data (serde), so a trace is
//! readable without the program or the policy that produced it.
//!
//! Memories are shared, not copied: a [`StepRecord`]'s s_t and s_{t+1} and the episode's s_1 are
//! `Arc`s, and the loop makes a new one only when the program's memory changed (init, an update
//! that changed it, `set_memory`). A program that returns the same large plan at every step holds
//! one copy of it however many steps are recorded.

use std::sync::Arc;

use hymes_runtime::types::{Constraint, Evidence, Judgment, Memory, Observation};
use serde::{Deserialize, Serialize};

pub use crate::arm::Mode;
pub use crate::protocol::{Identity, LoopSettings};

use crate::oracle::{OracleDecision, StageJudge};
use crate::pace::PaceDecision;
use crate::vlm::VlmAnswer;

/// The run's header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunMeta {
    pub hymes_version: String,
    pub mode: Mode,
    /// Who decided the program's stage events (traces of format 1: PACE, the only judge then).
    #[serde(default)]
    pub judge: StageJudge,
    pub policy: Identity,
    pub program: Option<Identity>,
    pub settings: LoopSettings,
}

/// One episode's header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    /// Position in the run, from 0.
    pub index: u32,
    pub task: String,
    pub category: String,
    pub instruction: String,
    pub seed: u64,
    pub mode: Mode,
    /// The arena's ordered stage names (ground truth).
    pub stages: Vec<String>,
    /// o_1, as the program saw it at init.
    pub first_observation: Observation,
    /// s_1 = Init(l, o_1); none for the baseline or when init failed.
    pub initial_memory: Option<Arc<Memory>>,
}

/// One PACE query: the evidence the program judged, its judgment, the VLM traffic and the vote.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QueryRecord {
    /// Exactly what `verify` received.
    pub evidence: Evidence,
    /// What `verify` returned.
    pub judgment: Judgment,
    /// The question sent to the VLM at this step, if one was.
    pub vlm_asked: Option<String>,
    /// Every VLM answer that arrived at this step (the one for the active stage, if any, is in
    /// `evidence.vlm`).
    pub vlm_answers: Vec<VlmAnswer>,
    pub decision: PaceDecision,
}

/// One control step: select, sample, envelope, execute, verify, vote, update.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Control step, from 0.
    pub control_step: u32,
    /// Arena step after execution, and its time.
    pub arena_step: u32,
    pub time_s: f64,
    /// The executed commands, rows of six (five joints then the jaw), after the safety envelope.
    pub executed: Vec<f64>,
    /// The whole sampled chunk before the envelope (denormalised).
    pub sampled: Vec<f64>,
    /// What the envelope did ("passed", "clamped N", "held: reason").
    pub envelope: String,
    /// Joint positions (five joints then the jaw) after execution.
    pub joints: Vec<f64>,
    /// TCP position after execution, metres, and the gripper opening 0..1.
    pub ee_position: [f64; 3],
    pub gripper: f64,
    /// s_t: the memory select and verify saw.
    pub memory: Option<Arc<Memory>>,
    /// R_t as the program selected it (the same `Arc` as the step before's when it selected the
    /// same).
    pub constraint: Option<Arc<Constraint>>,
    /// R_t of the executed sample (None when nothing steered) and lambda_t.
    pub constraint_value: Option<f64>,
    pub lambda: Option<f64>,
    /// The PACE query of this step.
    pub query: Option<QueryRecord>,
    /// e_t.
    pub event: bool,
    /// s_{t+1} (the same `Arc` as `memory` when the update changed nothing).
    pub memory_after: Option<Arc<Memory>>,
    /// o_{t+1}: what update saw, and what the next step's select sees.
    pub observation: Observation,
    /// The scorer's stages after execution, in order, with whether each is complete.
    pub truth: Vec<(String, bool)>,
    /// Whether each stage's check holds now (not latched), in `truth`'s order: with `truth`,
    /// what the oracle judge reads (empty in traces of format 1).
    #[serde(default)]
    pub truth_now: Vec<bool>,
    /// What the oracle judge decided about the active stage, when it judged this run and knew
    /// the stage; e_t (`event`) is then its decision, and `query` what PACE would have said.
    #[serde(default)]
    pub oracle: Option<OracleDecision>,
    /// A PNG frame of the scene after execution, when the run records frames.
    pub frame: Option<Vec<u8>>,
}

/// Why an episode ended early.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    /// Control step at which it happened.
    pub control_step: u32,
    /// Machine-readable kind: a [`hymes_runtime::ProgramError::kind`], or `policy`, `ground`.
    pub kind: String,
    pub message: String,
}

/// How an episode ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeOutcome {
    pub index: u32,
    pub task: String,
    pub category: String,
    pub seed: u64,
    pub mode: Mode,
    /// Completed stages / stages, 0..1.
    pub csr: f64,
    /// 1 when the goal holds at the end, else 0.
    pub tsr: f64,
    pub stages: Vec<(String, bool)>,
    /// The index of the task's first memory-dependent stage in `stages` (the scorer's
    /// [`Scorer::memory_stage`](hymes_env::Scorer::memory_stage)): an episode that failed with
    /// fewer stages completed stalled at a motion. `None`: the task has no aliasing witness, or
    /// it was not recorded (older reports and traces).
    #[serde(default)]
    pub memory_stage: Option<u32>,
    pub control_steps: u32,
    pub arena_steps: u32,
    /// Why it stopped: `goal`, `plan done`, `step limit`, `failure`.
    pub ended: String,
    pub failure: Option<Failure>,
    /// Stage transitions the program made: (control step, stage left).
    pub transitions: Vec<(u32, String)>,
    /// Largest fuel of one program call and the program's memory, bytes.
    pub fuel_peak: u64,
    /// Fuel of all the episode's program calls (its use of `Limits::episode_fuel`; 0 in traces
    /// written before it was recorded).
    #[serde(default)]
    pub episode_fuel: u64,
    pub memory_peak: usize,
    /// Chunks the envelope held (NaN or bad shape) or clamped.
    pub held_chunks: u32,
    pub clamped_chunks: u32,
    /// sha256 over what the episode did, step by step: the executed commands (f64 bits), the
    /// events and the active stage after each update. Equal digests: the same episode.
    pub digest: String,
}

/// `now` as a shared memory: `previous` itself when `now` equals it (nothing is copied), else a
/// new copy. The loop and replay call it after every update, so an unchanged memory is never
/// copied again.
pub fn share(previous: Option<&Arc<Memory>>, now: &Memory) -> Arc<Memory> {
    match previous {
        Some(p) if **p == *now => Arc::clone(p),
        _ => Arc::new(now.clone()),
    }
}
