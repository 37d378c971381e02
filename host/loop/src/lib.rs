//! # hymes-loop: the closed HyMeS loop
//!
//! Per control step (paper eqs. 3-6): select (C) -> guided sampling -> safety envelope -> execute
//! -> PACE evidence -> verify (V) -> vote -> update (U). This crate holds the pieces of that loop
//! that are the host's own:
//!
//! - [`Vote`] and [`Pace`]: Proprioception-And-Completion-driven stagE-switching. Each periodic
//!   query yields a judgment d_r (eq. 10) under the enabled [`Sources`]: with all of them
//!   (proprio, perception, vision; the default) the program's own d_r, otherwise the host's from
//!   exactly the enabled ones ([`rule_evidence`] splits a stage's rule into proprio and
//!   perception parts). The stage event fires when at least k of the last w judgments agree
//!   (eq. 11; 3 of 5 by default); the vote resets when the stage advances.
//! - The seams (crate hymes-env, re-exported): the loop drives an [`Environment`], sees the world
//!   through [`Perception`] and scores with a [`Scorer`] that nothing of the program's or the
//!   policy's reaches; a [`Simulator`] starts each episode's environment and scorer. The loop does
//!   not know which simulator (or robot) it runs.
//! - `steering`: the one steering core. It owns an episode's program, memory, PACE vote, noise
//!   stream and eq. 9's schedule state, and does its control step (select -> ground -> lambda ->
//!   the sampler's inputs -> envelope -> record) and its stage switch (`stage_switch`: verify ->
//!   vote -> update, the function [`replay()`] calls too). Its drivers: the arena's `episode`
//!   (one episode in a worker's lockstep batch, which `run` ([`run()`]) spreads over worker
//!   threads; `hymes robot` runs through it too) and [`ServedEpisode`] (a client executes the
//!   rows: `hymes serve`). `job` holds what they exchange (a [`Job`], [`RunSetup`], [`Finished`]).
//! - [`backends`]: the composition root's seams. The caller hands a run its policy sessions,
//!   each episode's perception and its VLM as factories ([`Backends`]); the loop builds none.
//! - [`oracle`]: the oracle-memory judge, the motor ceiling (EVALUATION.md rule 3): the scorer's
//!   truth decides a program's stage events instead of PACE ([`StageJudge`]); [`Arm`] names the
//!   bench's arms (baseline, hymes, oracle).
//! - [`Vlm`] backends: [`SimulatedVlm`] answers from what a camera could see when asked (the
//!   scorer's [`VlmTruth`]) through a seeded error model: time-correlated false positives and
//!   negatives, low-confidence guesses about occluded stages, a confidence on every answer,
//!   latency. Answers arrive later than questions: the control loop never waits for a VLM.
//!   [`OpenAiVlm`] asks an OpenAI-compatible chat-completions server (vLLM, llama.cpp, Ollama)
//!   on a worker thread. [`VlmBackend`] parses `--vlm` (`simulated`, `none`, `openai:<url>`).
//! - [`convert`]: the seams' views as the interface's types; [`ground`]: a program's symbolic
//!   constraint as the policy crate's numeric one (keypoints resolved to positions).

mod arm;
pub mod backends;
mod choice;
mod config;
pub mod convert;
mod episode;
mod error;
mod ground;
pub mod https;
mod job;
mod openai;
pub mod oracle;
mod pace;
mod program_reward;
pub mod protocol;
pub mod record;
mod replay;
mod run;
mod served;
mod stage_switch;
mod steering;
pub mod trace;
mod vlm;
mod worker;

pub use arm::{Arm, ArmError};
pub use backends::{Backends, PerceptionFactory, PolicyFactory, VlmFactory};
pub use choice::{VLM_API_KEY_VAR, VLM_MODEL_VAR, VlmChoiceError, VlmEnv};
pub use config::{Actor, LoopConfig, Prompt, StageChoice, VlmBackend};
pub use ground::{GroundError, ground};
pub use hymes_env::{
    ActionSpace, CameraView, EnvError, Environment, Keypoint, Percept, Perception,
    PerceptionConfig, PhysicsVariation, Scorer, SimulatedDetector, Simulator, SimulatorEpisode,
    TaskSpec, VlmTruth,
};
pub use job::{Finished, Job, LoopError, RunSetup, blocks, jobs};
pub use openai::{OpenAiConfig, OpenAiVlm, parse_verdict, request_body};
pub use oracle::{OracleDecision, StageJudge, oracle_decision};
pub use pace::{
    DEFAULT_K, DEFAULT_W, Evidence as PaceEvidence, Pace, PaceConfig, PaceDecision, RuleEvidence,
    Source, Sources, SourcesError, Vote, judgment_under, rule_evidence,
};
pub use protocol::{ArmProtocol, LoopSettings, Protocol, TaskProtocol, VlmProtocol};
pub use replay::{
    ActiveStage, Divergence, ReplayError, ReplayReport, Start, Transition, replay, replay_from,
};
pub use run::{finished_bound, run};
pub use served::{ServedConfig, ServedEpisode, ServedError, ServedStep};
pub use trace::{
    RecordedEpisode, Recovered, Trace, TraceError, TraceReader, TraceSummary, TraceWriter,
};
pub use vlm::{SimulatedVlm, Vlm, VlmAnswer, VlmErrorModel, VlmQuery};
