//! What a trace is, for its reader and its writer alike: the version of its layout (the
//! module docs of [`trace`](super)), one episode as it holds it, and what goes wrong writing or
//! reading one.

use std::path::{Path, PathBuf};

use crate::record::{EpisodeMeta, EpisodeOutcome, StepRecord};

/// Version of the layout above, in the run header's `format` entry. The reader also reads format
/// 2 (every step with s_t and s_{t+1} inline, `/hymes/memory` both at every step) and format 1
/// (as 2, and before the header carried the VLM backend, the whole perception config and the
/// judge, and steps their `truth_now` and `oracle`), and refuses any other.
pub const TRACE_FORMAT: &str = "3";

/// One episode as a trace holds it.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedEpisode {
    pub meta: EpisodeMeta,
    pub steps: Vec<StepRecord>,
    /// None when the episode was cut (a crash, or a run that stopped mid-episode).
    pub outcome: Option<EpisodeOutcome>,
}

/// What went wrong writing or reading a trace; each variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error("{}: cannot {action}: {source}", .path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: cannot write {what}: {source}", .path.display())]
    Write {
        path: PathBuf,
        what: String,
        #[source]
        source: mcap::McapError,
    },
    /// The writer was called out of order (a step outside an episode, two episodes open...).
    #[error("{}: {reason}", .path.display())]
    Usage { path: PathBuf, reason: String },
    #[error("{}: not an MCAP file: {reason}", .path.display())]
    NotMcap { path: PathBuf, reason: String },
    #[error(
        "{}: truncated: {reason} (a crash cuts a trace short; recovery reads what came before)",
        .path.display()
    )]
    Truncated { path: PathBuf, reason: String },
    #[error("{}: corrupt MCAP: {reason}", .path.display())]
    Corrupt { path: PathBuf, reason: String },
    /// A sound MCAP that is not a hymes trace (no run header, another trace format).
    #[error("{}: not a hymes trace: {reason}", .path.display())]
    NotATrace { path: PathBuf, reason: String },
    #[error("{}: metadata `{name}`: {reason}", .path.display())]
    BadMetadata {
        path: PathBuf,
        name: String,
        reason: String,
    },
    /// A message that is not what its topic's schema says, or that arrives out of order.
    #[error("{}: {topic} message {index}: {reason}", .path.display())]
    BadMessage {
        path: PathBuf,
        topic: String,
        /// Position among the messages of this topic, from 0.
        index: u64,
        reason: String,
    },
}

impl TraceError {
    /// The file involved.
    pub fn path(&self) -> &Path {
        match self {
            TraceError::Io { path, .. }
            | TraceError::Write { path, .. }
            | TraceError::Usage { path, .. }
            | TraceError::NotMcap { path, .. }
            | TraceError::Truncated { path, .. }
            | TraceError::Corrupt { path, .. }
            | TraceError::NotATrace { path, .. }
            | TraceError::BadMetadata { path, .. }
            | TraceError::BadMessage { path, .. } => path,
        }
    }
}
