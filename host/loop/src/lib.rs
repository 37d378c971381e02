//! # hymes-loop: the closed HyMeS loop
//!
//! Per control step (paper eqs. 3-6): select (C) -> guided sampling -> safety envelope -> execute
//! -> PACE evidence -> verify (V) -> vote -> update (U). This crate holds the pieces of that loop
//! that are the host's own:
//!
//! - [`Vote`] and [`Pace`]: Proprioception-And-Completion-driven stagE-switching. Each periodic
//!   query yields a judgment d_r = e_prop OR e_vlm (eq. 10); the stage event fires when at least k
//!   of the last w judgments agree (eq. 11); the vote resets when the stage advances.
//! - [`Vlm`] backends: [`SimulatedVlm`] reads the arena's ground truth through a seeded error model
//!   (false positives, false negatives, latency). Answers arrive later than questions: the control
//!   loop never waits for a VLM. [`OpenAiVlm`] asks an OpenAI-compatible chat-completions server
//!   (vLLM, llama.cpp, Ollama) on a worker thread.
//! - [`convert`]: the arena's views as the interface's types; [`ground`]: a program's symbolic
//!   constraint as the policy crate's numeric one (keypoints resolved to positions).

pub mod convert;
pub mod episode;
mod ground;
mod openai;
mod pace;
pub mod record;
mod replay;
pub mod trace;
mod vlm;

pub use episode::{Actor, Finished, Job, LoopConfig, LoopError, RunSetup, VlmBackend, jobs, run};
pub use ground::{GroundError, ground};
pub use openai::{OpenAiConfig, OpenAiVlm, parse_verdict, request_body};
pub use pace::{Evidence as PaceEvidence, Pace, PaceConfig, PaceDecision, Sources, Vote};
pub use replay::{
    ActiveStage, Divergence, ReplayError, ReplayReport, Start, Transition, replay, replay_from,
};
pub use trace::{
    RecordedEpisode, Recovered, Trace, TraceError, TraceReader, TraceSummary, TraceWriter,
};
pub use vlm::{SimulatedVlm, Vlm, VlmAnswer, VlmErrorModel, VlmQuery};
