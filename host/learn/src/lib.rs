//! # hymes-learn: the heuristic learning loop
//!
//! In the paper a coding agent writes the memory program and revises it from rollout feedback,
//! Edit(P, traces, verdicts). This crate is that loop over hymes' pieces: each round runs the
//! current program on development seeds with traces, writes a workspace for the agent (a copy of
//! the program crate, the failure digest, the SDK's docs), runs the agent there (any command,
//! time-bounded and without inherited secrets, or an OpenAI-compatible chat model), builds and
//! validates the candidate against the current program on the same seeds, and keeps it only if
//! it passes every check and beats the current TSR by a margin. Every kept program is packed as
//! a hymes-artifact whose lineage names its parent, the round, the traces and the scores. A state
//! file makes a run resumable; a report (JSON and an SVG of TSR by round) and a held-out run on
//! evaluation seeds close it.
//!
//! - [`Learner`] (`learner`): the rounds, the decision, packing, resuming.
//! - [`Agent`] (`agent`, `chat`, `patch`): who edits, how it is bounded, how a chat model's
//!   diff or file is applied.
//! - `workspace`: the agent's folder; `digest`: what it reads of the failures; `prompt`.
//! - [`Validator`] (`validation`): how a program is scored and checked: hymes-eval's
//!   [`validate`](hymes_eval::validate), the candidate against the current program as its
//!   reference, the margin as the minimum gain, the episodes recorded for the digest.
//! - [`State`] (`state`) and [`Report`] (`report`).
//!
//! `hymes learn` (the CLI) supplies the bounded build ([`Builder`]) and the bounded compile of
//! candidates (a [`hymes_eval::Compiler`]).

mod agent;
mod chat;
mod confine;
mod digest;
mod error;
mod learner;
mod patch;
mod prompt;
mod report;
mod state;
mod validation;
mod workspace;

pub use agent::{ALLOWED_ENV, Agent, AgentOutcome, AgentRun};
pub use chat::{API_KEY_VAR, ChatConfig, MODEL_VAR, apply_reply, reply_text, request_body};
pub use digest::digest;
pub use error::LearnError;
pub use learner::{Builder, FIRST_DEVELOPMENT_SEED, Learner, Settings};
pub use patch::apply as apply_diff;
pub use report::{HeldoutLine, Report, RoundLine};
pub use state::{Fingerprint, Heldout, Kept, Round, STATE_FILE, State};
pub use validation::{Evaluation, Plan, Reference, Validator};
pub use workspace::{
    DIGEST_FILE, Language, PROMPT_FILE, SDK_FILE, copy_crate, copy_program, language, sdk_docs,
    standalone_manifest,
};
