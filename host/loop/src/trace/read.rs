//! The trace reader. A trace is untrusted input (another lab's file, a crash's leftovers): it is
//! read as a stream of records with bounded record sizes and a bound on the message bytes in all
//! ([`TRACE_LIMIT`]), every chunk's CRC checked before its messages are used, and every failure a
//! [`TraceError`] naming the file and, for a message, its topic and position.
//!
//! MCAP lets a writer put 0 for "no CRC"; hymes always writes them, so a data section or summary
//! CRC of 0 is damage (or a way round the check), refused. A chunk's own CRC of 0 is caught by
//! the data section's CRC, which covers the chunk's bytes.

use std::collections::HashMap;
use std::fs::File;
use std::io::{ErrorKind, Read};
use std::path::{Path, PathBuf};

use base64::Engine as _;
use mcap::McapError;
use mcap::records::{MessageHeader, Metadata, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use serde::Deserialize;

use super::legacy;
use super::schema::{CompressedImageIn, EpisodeMsgIn, StepMsgIn, Topic};
use super::write::RUN_METADATA;
use super::{RecordedEpisode, TRACE_FORMAT, TraceError};
use crate::record::RunMeta;

/// Largest record (or decompressed chunk) the reader accepts, bytes.
const RECORD_LIMIT: usize = 256 << 20;
/// Most message bytes a trace may hold in all: the reader keeps the whole trace in memory, so a
/// file of highly compressed messages could otherwise take any amount of it.
pub const TRACE_LIMIT: u64 = 2 << 30;
/// Most bytes read from the file at once.
const READ_BLOCK: usize = 1 << 20;

/// A run as its trace holds it.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    pub run: RunMeta,
    pub episodes: Vec<RecordedEpisode>,
}

/// What [`TraceReader::recover`] could read, and why it stopped early.
#[derive(Debug)]
pub struct Recovered {
    pub trace: Trace,
    /// None when the whole file was sound.
    pub damage: Option<TraceError>,
}

/// Reads traces written by [`super::TraceWriter`].
#[derive(Debug, Clone, Copy)]
pub struct TraceReader;

impl TraceReader {
    /// Read a whole trace; any damage is an error.
    pub fn open(path: impl AsRef<Path>) -> Result<Trace, TraceError> {
        Self::open_within(path, TRACE_LIMIT)
    }

    /// [`TraceReader::open`] keeping at most `limit` message bytes.
    pub fn open_within(path: impl AsRef<Path>, limit: u64) -> Result<Trace, TraceError> {
        let mut reading = Reading::new(path.as_ref());
        reading.limit = limit;
        reading.run()?;
        reading.into_trace()
    }

    /// Read a trace up to its first damage (a crash cuts a trace at an arbitrary byte): the
    /// episodes before it, the last one without its outcome when it was cut. Errors only when
    /// nothing usable comes before the damage (no run header).
    pub fn recover(path: impl AsRef<Path>) -> Result<Recovered, TraceError> {
        let mut reading = Reading::new(path.as_ref());
        let damage = reading.run().err();
        match reading.into_trace() {
            Ok(trace) => Ok(Recovered { trace, damage }),
            Err(missing) => Err(damage.unwrap_or(missing)),
        }
    }
}

#[derive(Debug)]
struct Channel {
    topic_name: String,
    topic: Option<Topic>,
    encoding: String,
    messages: u64,
}

/// The episode index every hymes payload carries.
#[derive(Debug, Deserialize)]
struct Tagged {
    episode: u32,
}

struct Reading {
    path: PathBuf,
    records: u64,
    /// Message bytes read so far, and the most allowed.
    kept: u64,
    limit: u64,
    run: Option<RunMeta>,
    channels: HashMap<u16, Channel>,
    episodes: Vec<RecordedEpisode>,
    /// Whether the last episode is still open (started, not ended).
    open: bool,
    /// Frames from `/camera/scene` waiting for their step, by (episode, control step).
    frames: HashMap<(u32, u32), Vec<u8>>,
}

impl Reading {
    fn new(path: &Path) -> Reading {
        Reading {
            path: path.to_path_buf(),
            records: 0,
            kept: 0,
            limit: TRACE_LIMIT,
            run: None,
            channels: HashMap::new(),
            episodes: Vec::new(),
            open: false,
            frames: HashMap::new(),
        }
    }

    fn run(&mut self) -> Result<(), TraceError> {
        let io = |path: &Path, action, source| TraceError::Io {
            path: path.to_path_buf(),
            action,
            source,
        };
        let mut file = File::open(&self.path).map_err(|e| io(&self.path, "open the trace", e))?;
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_emit_chunks(false)
                .with_prevalidate_chunk_crcs(true)
                .with_validate_data_section_crc(true)
                .with_validate_summary_section_crc(true)
                .with_check_finishes_after_end_magic(true)
                .with_record_length_limit(RECORD_LIMIT),
        );
        while let Some(event) = reader.next_event() {
            match event {
                Err(e) => return Err(self.mcap_error(e)),
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let buf = reader.insert(need.clamp(1, READ_BLOCK));
                    let read = loop {
                        match file.read(buf) {
                            Ok(n) => break n,
                            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                            Err(e) => return Err(io(&self.path, "read the trace", e)),
                        }
                    };
                    reader.notify_read(read);
                }
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    let record = mcap::parse_record(opcode, data).map_err(|e| self.corrupt(e))?;
                    self.records += 1;
                    self.record(record)?;
                }
            }
        }
        Ok(())
    }

    fn into_trace(self) -> Result<Trace, TraceError> {
        let Some(run) = self.run else {
            return Err(TraceError::NotATrace {
                path: self.path,
                reason: format!(
                    "no `{RUN_METADATA}` run header (not written by hymes, or cut before it)"
                ),
            });
        };
        Ok(Trace {
            run,
            episodes: self.episodes,
        })
    }

    fn record(&mut self, record: Record<'_>) -> Result<(), TraceError> {
        match record {
            Record::Channel(c) => {
                self.channels.insert(
                    c.id,
                    Channel {
                        topic: Topic::from_name(&c.topic),
                        topic_name: c.topic,
                        encoding: c.message_encoding,
                        messages: 0,
                    },
                );
                Ok(())
            }
            Record::Message { header, data } => {
                self.kept = self.kept.saturating_add(data.len() as u64);
                if self.kept > self.limit {
                    return Err(TraceError::Corrupt {
                        path: self.path.clone(),
                        reason: format!(
                            "more than {} bytes of messages, the most a trace may hold",
                            self.limit
                        ),
                    });
                }
                self.message(header, &data)
            }
            Record::Metadata(m) => self.metadata(m),
            Record::DataEnd(end) if end.data_section_crc == 0 => Err(self.no_crc("data section")),
            Record::Footer(footer) if footer.summary_start != 0 && footer.summary_crc == 0 => {
                Err(self.no_crc("summary section"))
            }
            _ => Ok(()),
        }
    }

    /// A CRC of 0 ("not computed"), which hymes never writes.
    fn no_crc(&self, what: &str) -> TraceError {
        TraceError::Corrupt {
            path: self.path.clone(),
            reason: format!("the {what} has no CRC (0), so it cannot be checked"),
        }
    }

    fn metadata(&mut self, m: Metadata) -> Result<(), TraceError> {
        if m.name != RUN_METADATA {
            return Ok(());
        }
        let bad = |reason: String| TraceError::BadMetadata {
            path: self.path.clone(),
            name: m.name.clone(),
            reason,
        };
        if self.run.is_some() {
            return Err(bad("a second run header".into()));
        }
        let format = match m.metadata.get("format").map(String::as_str) {
            Some(f @ (TRACE_FORMAT | legacy::FORMAT)) => f,
            Some(other) => {
                return Err(TraceError::NotATrace {
                    path: self.path.clone(),
                    reason: format!(
                        "trace format {other:?}; this hymes reads formats {:?} and {TRACE_FORMAT:?}",
                        legacy::FORMAT
                    ),
                });
            }
            None => return Err(bad("no `format` entry".into())),
        };
        let json = m
            .metadata
            .get("json")
            .ok_or_else(|| bad("no `json` entry".into()))?;
        let run = if format == legacy::FORMAT {
            legacy::run_meta(json)
        } else {
            serde_json::from_str::<RunMeta>(json)
        }
        .map_err(|e| {
            bad(format!(
                "`json` is not a run header of format {format}: {e}"
            ))
        })?;
        self.run = Some(run);
        Ok(())
    }

    fn message(&mut self, header: MessageHeader, data: &[u8]) -> Result<(), TraceError> {
        let Some(channel) = self.channels.get_mut(&header.channel_id) else {
            return Err(TraceError::Corrupt {
                path: self.path.clone(),
                reason: format!(
                    "message {} on channel {}, which no channel record defines",
                    header.sequence, header.channel_id
                ),
            });
        };
        let index = channel.messages;
        channel.messages += 1;
        let Some(topic) = channel.topic else {
            // Someone else's topic: not ours to judge.
            return Ok(());
        };
        let bad = |reason: String| TraceError::BadMessage {
            path: self.path.clone(),
            topic: channel.topic_name.clone(),
            index,
            reason,
        };
        if channel.encoding != "json" {
            return Err(bad(format!(
                "message encoding `{}`, expected `json`",
                channel.encoding
            )));
        }
        let parse_error =
            |e: serde_json::Error| bad(format!("not a valid {} message: {e}", topic.schema_name()));
        let open = self
            .episodes
            .last()
            .filter(|_| self.open)
            .map(|e| e.meta.index);
        match topic {
            Topic::Episode => {
                let msg: EpisodeMsgIn = super::finite::from_slice(data).map_err(parse_error)?;
                match (msg.kind.as_str(), msg.meta, msg.outcome) {
                    ("start", Some(meta), _) => {
                        if let Some(current) = open {
                            return Err(bad(format!(
                                "episode {} starts while episode {current} is open",
                                msg.episode
                            )));
                        }
                        if meta.index != msg.episode {
                            return Err(bad(format!(
                                "the start of episode {} carries the header of episode {}",
                                msg.episode, meta.index
                            )));
                        }
                        if self.episodes.iter().any(|e| e.meta.index == meta.index) {
                            return Err(bad(format!("episode {} starts twice", meta.index)));
                        }
                        self.episodes.push(RecordedEpisode {
                            meta,
                            steps: Vec::new(),
                            outcome: None,
                        });
                        self.open = true;
                    }
                    ("end", _, Some(outcome)) => {
                        if open != Some(msg.episode) || outcome.index != msg.episode {
                            return Err(bad(format!(
                                "the end of episode {} (outcome of episode {}) while {}",
                                msg.episode,
                                outcome.index,
                                open_text(open)
                            )));
                        }
                        if let Some(episode) = self.episodes.last_mut() {
                            episode.outcome = Some(outcome);
                        }
                        self.open = false;
                    }
                    (kind, _, _) => {
                        return Err(bad(format!(
                            "kind {kind:?} without its meta or outcome (expected start with meta, end with outcome)"
                        )));
                    }
                }
            }
            Topic::Step => {
                let msg: StepMsgIn = super::finite::from_slice(data).map_err(parse_error)?;
                if open != Some(msg.episode) {
                    return Err(bad(format!(
                        "a step of episode {} while {}",
                        msg.episode,
                        open_text(open)
                    )));
                }
                let has_frame = msg.has_frame;
                let episode = msg.episode;
                let mut record = msg.into_record();
                if has_frame {
                    let frame = self.frames.remove(&(episode, record.control_step));
                    if frame.is_none() {
                        return Err(bad(format!(
                            "control step {} has a frame, but no {} image for it came before",
                            record.control_step,
                            Topic::Camera.name()
                        )));
                    }
                    record.frame = frame;
                }
                if let Some(e) = self.episodes.last_mut() {
                    e.steps.push(record);
                }
            }
            Topic::Camera => {
                let msg: CompressedImageIn =
                    super::finite::from_slice(data).map_err(parse_error)?;
                if open != Some(msg.episode) {
                    return Err(bad(format!(
                        "an image of episode {} while {}",
                        msg.episode,
                        open_text(open)
                    )));
                }
                let png = base64::engine::general_purpose::STANDARD
                    .decode(msg.data.as_bytes())
                    .map_err(|e| bad(format!("`data` is not base64: {e}")))?;
                self.frames.insert((msg.episode, msg.step), png);
            }
            _ => {
                // A view: replay does not read it, but it must still be a hymes payload of the
                // open episode.
                let msg: Tagged = super::finite::from_slice(data).map_err(parse_error)?;
                if open != Some(msg.episode) {
                    return Err(bad(format!(
                        "a message of episode {} while {}",
                        msg.episode,
                        open_text(open)
                    )));
                }
            }
        }
        Ok(())
    }

    fn mcap_error(&self, e: McapError) -> TraceError {
        let path = self.path.clone();
        match e {
            McapError::Io(source) => TraceError::Io {
                path,
                action: "read the trace",
                source,
            },
            McapError::BadMagic | McapError::UnexpectedEof if self.records == 0 => {
                TraceError::NotMcap {
                    path,
                    reason: "it does not start with the MCAP magic and header".into(),
                }
            }
            McapError::UnexpectedEof => TraceError::Truncated {
                path,
                reason: "the file ends inside a record or before its footer".into(),
            },
            other => self.corrupt(other),
        }
    }

    fn corrupt(&self, e: McapError) -> TraceError {
        TraceError::Corrupt {
            path: self.path.clone(),
            reason: e.to_string(),
        }
    }
}

fn open_text(open: Option<u32>) -> String {
    match open {
        Some(i) => format!("episode {i} is open"),
        None => "no episode is open".into(),
    }
}
