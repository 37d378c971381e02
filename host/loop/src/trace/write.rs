//! The trace writer: serialises each record on the calling thread into zstd-compressed MCAP
//! chunks (compression on the calling thread too: no worker pool), one file per run.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use base64::Engine as _;
use mcap::records::{MessageHeader, Metadata};
use serde::Serialize;

use super::format::{TRACE_FORMAT, TraceError};
use super::schema::{
    ChunkMsg, CompressedImage, ConstraintMsg, EpisodeMsg, EventMsg, Joint, JointStates, MemoryMsg,
    PaceMsg, Pose, PoseInFrame, Quaternion, StageTruth, StepMsg, Time, Topic, TruthMsg, Xyz,
};
use crate::job::Finished;
use crate::record::{EpisodeMeta, EpisodeOutcome, RunMeta, StepRecord};
use hymes_runtime::types::Memory;

/// Metadata record names.
pub(super) const RUN_METADATA: &str = "hymes.run";
pub(super) const EPISODE_METADATA: &str = "hymes.episode";

/// Gap between one episode's last message and the next episode's start, nanoseconds.
const EPISODE_GAP_NS: u64 = 1_000_000_000;

/// The jaw's name after the SO-101's five arm joints.
const JAW: &str = "gripper";

/// What a finished trace holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TraceSummary {
    pub episodes: u32,
    pub steps: u64,
    pub messages: u64,
    /// Size of the file, bytes.
    pub bytes: u64,
}

#[derive(Debug, Clone, Copy)]
enum State {
    /// Between episodes; the next one starts at this log time.
    Between { next_start_ns: u64 },
    Open {
        episode: u32,
        start_ns: u64,
        last_ns: u64,
    },
}

/// Writes one run's trace: [`create`](Self::create), then per episode
/// [`begin_episode`](Self::begin_episode), [`step`](Self::step)s and
/// [`end_episode`](Self::end_episode), then [`finish`](Self::finish) (dropping the writer
/// finishes the file too, but swallows the error).
pub struct TraceWriter {
    path: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    channels: [u16; Topic::ALL.len()],
    sequence: [u32; Topic::ALL.len()],
    state: State,
    /// The open episode's memory versions.
    memories: Versions,
    buf: Vec<u8>,
    summary: TraceSummary,
}

/// The memory versions of the open episode: the last one written, and the next number.
#[derive(Debug, Default)]
struct Versions {
    last: Option<(u32, Arc<Memory>)>,
    next: u32,
}

impl Versions {
    /// The version `memory` has: the last one written when it is that memory (the same `Arc`, or
    /// equal), else None (it must be written as version `self.next`).
    fn known(&self, memory: &Arc<Memory>) -> Option<u32> {
        let (version, last) = self.last.as_ref()?;
        (Arc::ptr_eq(last, memory) || **last == **memory).then_some(*version)
    }
}

impl std::fmt::Debug for TraceWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TraceWriter")
            .field("path", &self.path)
            .field("state", &self.state)
            .field("summary", &self.summary)
            .finish_non_exhaustive()
    }
}

impl TraceWriter {
    /// Create (or truncate) `path` and write the run header.
    pub fn create(path: impl AsRef<Path>, run: &RunMeta) -> Result<TraceWriter, TraceError> {
        let path = path.as_ref().to_path_buf();
        let file = File::create(&path).map_err(|source| TraceError::Io {
            path: path.clone(),
            action: "create the trace",
            source,
        })?;
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .library(format!("hymes {}", env!("CARGO_PKG_VERSION")));
        let fail = |what: &str, source| TraceError::Write {
            path: path.clone(),
            what: what.into(),
            source,
        };
        let mut mcap = options
            .create(BufWriter::new(file))
            .map_err(|e| fail("the MCAP header", e))?;

        let run_json = serde_json::to_string(run).map_err(|e| TraceError::Usage {
            path: path.clone(),
            reason: format!("cannot serialise the run header: {e}"),
        })?;
        let program = run.program.as_ref();
        let metadata: BTreeMap<String, String> = [
            ("format", TRACE_FORMAT.to_string()),
            ("hymes_version", run.hymes_version.clone()),
            ("mode", run.mode.as_str().to_string()),
            ("judge", run.judge.as_str().to_string()),
            ("policy", run.policy.name.clone()),
            ("policy_digest", run.policy.digest.clone()),
            (
                "program",
                program.map(|p| p.name.clone()).unwrap_or_default(),
            ),
            (
                "program_digest",
                program.map(|p| p.digest.clone()).unwrap_or_default(),
            ),
            ("json", run_json),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        mcap.write_metadata(&Metadata {
            name: RUN_METADATA.into(),
            metadata,
        })
        .map_err(|e| fail("the run header", e))?;

        let mut channels = [0u16; Topic::ALL.len()];
        for topic in Topic::ALL {
            let schema = serde_json::to_vec(&topic.schema()).map_err(|e| TraceError::Usage {
                path: path.clone(),
                reason: format!("cannot serialise the schema of {}: {e}", topic.name()),
            })?;
            let what = format!("the channel {}", topic.name());
            let schema_id = mcap
                .add_schema(topic.schema_name(), "jsonschema", &schema)
                .map_err(|e| fail(&what, e))?;
            channels[topic as usize] = mcap
                .add_channel(schema_id, topic.name(), "json", &BTreeMap::new())
                .map_err(|e| fail(&what, e))?;
        }
        mcap.flush().map_err(|e| fail("the run header", e))?;
        Ok(TraceWriter {
            path,
            mcap,
            channels,
            sequence: [0; Topic::ALL.len()],
            state: State::Between { next_start_ns: 0 },
            memories: Versions::default(),
            buf: Vec::with_capacity(64 << 10),
            summary: TraceSummary {
                episodes: 0,
                steps: 0,
                messages: 0,
                bytes: 0,
            },
        })
    }

    /// The trace's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What has been written so far (`bytes` stays 0 until [`finish`](Self::finish)).
    pub fn summary(&self) -> TraceSummary {
        self.summary
    }

    /// Write one finished episode whole: its start, its steps, its end. A run calls it as each
    /// episode finishes, in the order they finish (episode indexes need not come in order), so
    /// the writer holds no episode back for a slower one.
    pub fn episode(&mut self, finished: &Finished) -> Result<(), TraceError> {
        self.begin_episode(&finished.meta)?;
        for step in &finished.steps {
            self.step(step)?;
        }
        self.end_episode(&finished.outcome)
    }

    /// Start an episode: its metadata record and its `/hymes/episode` start message, flushed.
    pub fn begin_episode(&mut self, meta: &EpisodeMeta) -> Result<(), TraceError> {
        let start_ns = match self.state {
            State::Between { next_start_ns } => next_start_ns,
            State::Open { episode, .. } => {
                return Err(self.usage(format!(
                    "episode {} begun while episode {episode} is still open (end it first)",
                    meta.index
                )));
            }
        };
        let metadata: BTreeMap<String, String> = [
            ("index", meta.index.to_string()),
            ("task", meta.task.clone()),
            ("category", meta.category.clone()),
            ("instruction", meta.instruction.clone()),
            ("seed", meta.seed.to_string()),
            ("mode", meta.mode.as_str().to_string()),
            ("start_ns", start_ns.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        self.mcap
            .write_metadata(&Metadata {
                name: EPISODE_METADATA.into(),
                metadata,
            })
            .map_err(|source| {
                self.write_error(format!("episode {}'s metadata", meta.index), source)
            })?;
        self.state = State::Open {
            episode: meta.index,
            start_ns,
            last_ns: start_ns,
        };
        self.memories = Versions::default();
        let timestamp = Time::from_ns(start_ns);
        // s_1 goes to /hymes/memory as version 0; the header refers to it.
        let shown = EpisodeMeta {
            initial_memory: None,
            ..meta.clone()
        };
        self.message(
            Topic::Episode,
            start_ns,
            &EpisodeMsg {
                timestamp,
                episode: meta.index,
                kind: "start",
                meta: Some(&shown),
                initial_memory_version: meta.initial_memory.as_ref().map(|_| 0),
                outcome: None,
            },
        )?;
        self.memory_version(meta.index, 0, start_ns, meta.initial_memory.as_ref())?;
        self.summary.episodes += 1;
        self.flush(meta.index)
    }

    /// Record one control step of the open episode.
    pub fn step(&mut self, step: &StepRecord) -> Result<(), TraceError> {
        let State::Open {
            episode,
            start_ns,
            last_ns,
        } = self.state
        else {
            return Err(self.usage(format!(
                "control step {} recorded outside an episode (begin one first)",
                step.control_step
            )));
        };
        let ns = start_ns.saturating_add(seconds_to_ns(step.time_s));
        self.state = State::Open {
            episode,
            start_ns,
            last_ns: last_ns.max(ns),
        };
        let t = Time::from_ns(ns);
        let s = step.control_step;

        let names = hymes_so101::JOINT_NAMES.iter().copied().chain([JAW]);
        let mut joints: Vec<Joint<'_>> = names
            .zip(&step.joints)
            .map(|(name, position)| Joint {
                name,
                position: *position,
            })
            .collect();
        let named = joints.len();
        let extra: Vec<String> = (named..step.joints.len())
            .map(|i| format!("joint_{i}"))
            .collect();
        joints.extend(extra.iter().zip(&step.joints[named..]).map(|(n, p)| Joint {
            name: n,
            position: *p,
        }));
        self.message(
            Topic::JointState,
            ns,
            &JointStates {
                timestamp: t,
                joints,
                episode,
                step: s,
            },
        )?;

        let [x, y, z] = step.ee_position;
        self.message(
            Topic::Tcp,
            ns,
            &PoseInFrame {
                timestamp: t,
                frame_id: "base",
                pose: Pose {
                    position: Xyz { x, y, z },
                    orientation: Quaternion::IDENTITY,
                },
                episode,
                step: s,
            },
        )?;

        if let Some(png) = &step.frame {
            self.message(
                Topic::Camera,
                ns,
                &CompressedImage {
                    timestamp: t,
                    frame_id: "camera",
                    data: base64::engine::general_purpose::STANDARD.encode(png),
                    format: "png",
                    episode,
                    step: s,
                },
            )?;
        }

        self.message(
            Topic::Chunk,
            ns,
            &ChunkMsg {
                timestamp: t,
                episode,
                step: s,
                sampled: &step.sampled,
                executed: &step.executed,
                envelope: &step.envelope,
            },
        )?;
        // A memory is written once per change: the step refers to it by version.
        let before = self.memory_version(episode, s, ns, step.memory.as_ref())?;
        let after = match (&step.memory_after, &step.memory) {
            (Some(a), Some(b)) if Arc::ptr_eq(a, b) => before,
            (after, _) => self.memory_version(episode, s, ns, after.as_ref())?,
        };
        self.message(
            Topic::Constraint,
            ns,
            &ConstraintMsg {
                timestamp: t,
                episode,
                step: s,
                constraint: step.constraint.as_deref(),
                value: step.constraint_value,
                lambda: step.lambda,
            },
        )?;
        if let Some(query) = &step.query {
            self.message(
                Topic::Pace,
                ns,
                &PaceMsg {
                    timestamp: t,
                    episode,
                    step: s,
                    query,
                },
            )?;
        }
        if step.event {
            let before = step.memory.as_deref();
            let stage_name = |m: &Memory| -> Option<String> {
                m.plan.get(m.active as usize).map(|st| st.name.clone())
            };
            let left = before.and_then(stage_name);
            let entered = step.memory_after.as_deref().and_then(stage_name);
            self.message(
                Topic::Event,
                ns,
                &EventMsg {
                    timestamp: t,
                    episode,
                    step: s,
                    stage_left: left.as_deref(),
                    stage_index: before.map(|m| m.active),
                    stage_entered: entered.as_deref(),
                    judged_by: if step.oracle.is_some() {
                        "oracle"
                    } else {
                        "pace"
                    },
                },
            )?;
        }
        self.message(
            Topic::Truth,
            ns,
            &TruthMsg {
                timestamp: t,
                episode,
                step: s,
                stages: step
                    .truth
                    .iter()
                    .enumerate()
                    .map(|(k, (name, done))| StageTruth {
                        name,
                        done: *done,
                        holds: step.truth_now.get(k).copied(),
                    })
                    .collect(),
            },
        )?;
        self.message(
            Topic::Step,
            ns,
            &StepMsg::new(t, episode, step, [before, after]),
        )?;
        self.summary.steps += 1;
        Ok(())
    }

    /// End the open episode with its outcome, and flush it to the file.
    pub fn end_episode(&mut self, outcome: &EpisodeOutcome) -> Result<(), TraceError> {
        let State::Open {
            episode, last_ns, ..
        } = self.state
        else {
            return Err(self.usage(format!("episode {} ended but none is open", outcome.index)));
        };
        if outcome.index != episode {
            return Err(self.usage(format!(
                "the outcome of episode {} ends episode {episode}",
                outcome.index
            )));
        }
        self.message(
            Topic::Episode,
            last_ns,
            &EpisodeMsg {
                timestamp: Time::from_ns(last_ns),
                episode,
                kind: "end",
                meta: None,
                initial_memory_version: None,
                outcome: Some(outcome),
            },
        )?;
        self.state = State::Between {
            next_start_ns: last_ns.saturating_add(EPISODE_GAP_NS),
        };
        self.flush(episode)
    }

    /// Write the summary, footer and end magic, and flush the file. An episode still open stays
    /// without an outcome (the reader reports it so).
    pub fn finish(mut self) -> Result<TraceSummary, TraceError> {
        self.mcap.finish().map_err(|source| TraceError::Write {
            path: self.path.clone(),
            what: "the summary and footer".into(),
            source,
        })?;
        let file = self.mcap.into_inner();
        let file = file.into_inner().map_err(|e| TraceError::Io {
            path: self.path.clone(),
            action: "flush the trace",
            source: e.into_error(),
        })?;
        let bytes = file.metadata().map(|m| m.len()).unwrap_or(0);
        Ok(TraceSummary {
            bytes,
            ..self.summary
        })
    }

    /// The version of `memory` in the open episode, writing it to `/hymes/memory` first when it
    /// is not the last one written (None: no memory).
    fn memory_version(
        &mut self,
        episode: u32,
        step: u32,
        log_time: u64,
        memory: Option<&Arc<Memory>>,
    ) -> Result<Option<u32>, TraceError> {
        let Some(memory) = memory else {
            return Ok(None);
        };
        if let Some(version) = self.memories.known(memory) {
            return Ok(Some(version));
        }
        let version = self.memories.next;
        self.message(
            Topic::Memory,
            log_time,
            &MemoryMsg {
                timestamp: Time::from_ns(log_time),
                episode,
                step,
                version,
                memory,
            },
        )?;
        self.memories = Versions {
            last: Some((version, Arc::clone(memory))),
            next: version.saturating_add(1),
        };
        Ok(Some(version))
    }

    fn message<T: Serialize>(
        &mut self,
        topic: Topic,
        log_time: u64,
        payload: &T,
    ) -> Result<(), TraceError> {
        self.buf.clear();
        if let Err(e) = serde_json::to_writer(&mut self.buf, &super::finite::Finite(payload)) {
            return Err(self.usage(format!("cannot serialise a {} message: {e}", topic.name())));
        }
        let i = topic as usize;
        let header = MessageHeader {
            channel_id: self.channels[i],
            sequence: self.sequence[i],
            log_time,
            publish_time: log_time,
        };
        self.sequence[i] = self.sequence[i].wrapping_add(1);
        self.summary.messages += 1;
        self.mcap
            .write_to_known_channel(&header, &self.buf)
            .map_err(|source| TraceError::Write {
                path: self.path.clone(),
                what: format!("a {} message", topic.name()),
                source,
            })
    }

    fn flush(&mut self, episode: u32) -> Result<(), TraceError> {
        self.mcap
            .flush()
            .map_err(|source| self.write_error(format!("episode {episode} (flush)"), source))
    }

    fn usage(&self, reason: String) -> TraceError {
        TraceError::Usage {
            path: self.path.clone(),
            reason,
        }
    }

    fn write_error(&self, what: String, source: mcap::McapError) -> TraceError {
        TraceError::Write {
            path: self.path.clone(),
            what,
            source,
        }
    }
}

/// A step time as nanoseconds from the episode start; a negative or non-finite time is 0.
fn seconds_to_ns(time_s: f64) -> u64 {
    if time_s.is_finite() && time_s > 0.0 {
        // `as` saturates at u64::MAX for absurd times.
        (time_s * 1e9).round() as u64
    } else {
        0
    }
}
