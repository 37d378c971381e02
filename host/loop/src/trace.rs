//! Traces: one MCAP file per run that Foxglove opens and [`crate::replay`] reads back.
//!
//! ```text
//! magic | header | metadata hymes.run (RunMeta: mode, judge, policy, program, the loop's settings)
//!       | metadata hymes.episode 0 | chunk: /hymes/episode start, per step: robot, camera, hymes.* views, /hymes/step | chunk ... | flush
//!       | metadata hymes.episode 1 | ...                                                                                       | flush
//!       | data end | summary (schemas, channels, statistics, chunk and metadata indexes) | footer | magic
//! ```
//!
//! Episodes are consecutive segments in log time: an episode starts one second after the previous
//! one's last message, and a message's log time is that start plus the step's `time_s`. Every
//! payload carries its `episode` (and per-step payloads their `step`), so a panel filtered on one
//! episode needs no time arithmetic. The writer finishes a chunk and flushes the file at each
//! episode boundary: a crash loses at most the episode in progress, and
//! [`TraceReader::recover`] reads everything before it.
//!
//! | topic | schema | per |
//! | --- | --- | --- |
//! | `/robot/joint_state` | `foxglove.JointStates` (one `foxglove.JointState` per SO-101 joint and the jaw) | step |
//! | `/robot/tcp` | `foxglove.PoseInFrame` (frame `base`, identity orientation) | step |
//! | `/camera/scene` | `foxglove.CompressedImage` (PNG, base64) | step with a frame |
//! | `/hymes/chunk` | `hymes.Chunk`: sampled, executed, envelope | step |
//! | `/hymes/memory` | `hymes.Memory`: one memory and its version (from 0, s_1) | change of memory |
//! | `/hymes/constraint` | `hymes.Constraint`: R_t, its value, lambda_t | step |
//! | `/hymes/pace` | `hymes.Pace`: the [`QueryRecord`](crate::record::QueryRecord) | step with a query |
//! | `/hymes/event` | `hymes.Event`: the stage left, and who decided it (PACE or the oracle) | step where e_t fired |
//! | `/hymes/truth` | `hymes.Truth`: the scorer's stage verdicts, done (latched) and holding now | step |
//! | `/hymes/episode` | `hymes.Episode`: EpisodeMeta at start, EpisodeOutcome at end | episode |
//! | `/hymes/step` | `hymes.Step`: the whole [`StepRecord`](crate::record::StepRecord) but its frame, s_t and s_{t+1} by version | step |
//!
//! A memory is written once per change, not per step: `/hymes/memory` carries s_1 (version 0,
//! right after the episode's start; the start message names it in `initial_memory_version`) and
//! then each memory an update made that differs from the one before it, each before the first
//! step that refers to it; a step gives `memory_version` (s_t) and `memory_after_version`
//! (s_{t+1}). A program whose memory never changes costs one memory per episode, however long.
//!
//! Episodes are written in the order they finish (a run never holds a finished episode back for
//! a slower one), each with its index; the reader returns them in index order.
//!
//! Schemas are JSON Schema (`jsonschema`, no `$ref`), messages JSON, times `{sec, nsec}`. Replay
//! reads `/hymes/episode` and `/hymes/step`, and takes each step's frame back from
//! `/camera/scene` (the PNG is stored once, as Foxglove wants it). Every number of every hymes
//! message, at any depth, keeps a non-finite value as the string `NaN`, `inf` or `-inf` (a sampled
//! chunk the envelope held for NaN, or a sensor's NaN inside an observation, must read back as it
//! was; serde_json alone would write `null`).

mod finite;
mod format;
mod legacy;
mod read;
mod schema;
#[cfg(test)]
pub(crate) mod tests;
mod write;

pub use format::{RecordedEpisode, TRACE_FORMAT, TraceError};
pub use read::{Recovered, Trace, TraceReader};
pub use write::{TraceSummary, TraceWriter};
