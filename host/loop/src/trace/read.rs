//! The trace reader. A trace is untrusted input (another lab's file, a crash's leftovers): it is
//! read as a stream of records with bounded record sizes and a bound on the message bytes in all
//! ([`TRACE_LIMIT`]), every chunk's CRC checked before its messages are used, and every failure a
//! [`TraceError`] naming the file and, for a message, its topic and position.
//!
//! MCAP lets a writer put 0 for "no CRC"; hymes always writes them, so a CRC of 0 is damage (or a
//! way round the check), refused: a data section's or a summary's, and a chunk's, which is refused
//! as soon as its header is read (before any of its records is used), so that
//! [`TraceReader::recover`] (which never reaches the data section's CRC of a cut file) keeps only
//! what came before it. The error names the chunk (its position among the chunks and its byte
//! offset).
//!
//! Memories: a format-3 step refers to s_t and s_{t+1} by their version on `/hymes/memory`, which
//! must have come before it in the same episode (versions counted from 0 in order); the records
//! read back share one `Arc` per version. Formats 1 and 2 carry the memories inline in every step;
//! a step's memory equal to the one before shares its `Arc` too.

use std::collections::HashMap;
use std::fs::File;
use std::io::{ErrorKind, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use base64::Engine as _;
use mcap::McapError;
use mcap::records::{MessageHeader, Metadata, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use serde::Deserialize;

use super::format::{RecordedEpisode, TRACE_FORMAT, TraceError};
use super::legacy;
use super::schema::{CompressedImageIn, EpisodeMsgIn, MemoryMsgIn, StepMsgIn, Topic};
use super::write::RUN_METADATA;
use crate::record::RunMeta;
use hymes_runtime::types::Memory;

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

/// Reads traces written by [`TraceWriter`](super::TraceWriter).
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
    /// Whether steps carry their memories inline (formats 1 and 2) rather than by version.
    inline_memories: bool,
    /// The open episode's memories by version (format 3), and the version of its s_1.
    versions: Vec<Arc<Memory>>,
    initial_version: Option<u32>,
    /// The last inline memory read (formats 1 and 2), shared by the steps equal to it.
    last_inline: Option<Arc<Memory>>,
    /// The file's top-level records as read, for the chunks' CRCs.
    chunks: ChunkScan,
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
            inline_memories: false,
            versions: Vec::new(),
            initial_version: None,
            last_inline: None,
            chunks: ChunkScan::default(),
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
                    // A chunk without a CRC is refused before the reader sees its bytes.
                    if let Err(chunk) = self.chunks.feed(&buf[..read]) {
                        return Err(TraceError::Corrupt {
                            path: self.path.clone(),
                            reason: format!(
                                "chunk {} (the record at byte {}) has no CRC (0), so its records \
                                 cannot be checked (hymes writes every chunk's CRC)",
                                chunk.index, chunk.offset
                            ),
                        });
                    }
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

    /// The trace, its episodes in index order (a run records them in the order they finished).
    fn into_trace(mut self) -> Result<Trace, TraceError> {
        self.episodes.sort_by_key(|e| e.meta.index);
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
            Some(f @ (TRACE_FORMAT | legacy::FORMAT_2 | legacy::FORMAT)) => f,
            Some(other) => {
                return Err(TraceError::NotATrace {
                    path: self.path.clone(),
                    reason: format!(
                        "trace format {other:?}; this hymes reads formats {:?}, {:?} and \
                         {TRACE_FORMAT:?}",
                        legacy::FORMAT,
                        legacy::FORMAT_2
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
        self.inline_memories = format != TRACE_FORMAT;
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
                        self.versions.clear();
                        self.last_inline = None;
                        self.initial_version = if self.inline_memories {
                            None
                        } else {
                            msg.initial_memory_version
                        };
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
                        let Some(episode) = self.episodes.last_mut() else {
                            return Err(bad("an end without its episode".into()));
                        };
                        if let Some(v) = self.initial_version
                            && episode.meta.initial_memory.is_none()
                        {
                            return Err(bad(format!(
                                "episode {} ends, but its initial memory (version {v} on {}) \
                                 never came",
                                msg.episode,
                                Topic::Memory.name()
                            )));
                        }
                        episode.outcome = Some(outcome);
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
                let mut msg: StepMsgIn = super::finite::from_slice(data).map_err(parse_error)?;
                if open != Some(msg.episode) {
                    return Err(bad(format!(
                        "a step of episode {} while {}",
                        msg.episode,
                        open_text(open)
                    )));
                }
                let has_frame = msg.has_frame;
                let episode = msg.episode;
                let memories = if self.inline_memories {
                    msg.take_inline()
                        .map(|m| m.map(|m| share_inline(&mut self.last_inline, m)))
                } else {
                    let version =
                        |v: Option<u32>| match v {
                            None => Ok(None),
                            Some(v) => self.versions.get(v as usize).cloned().map(Some).ok_or_else(
                                || {
                                    bad(format!(
                                        "refers to memory version {v} of episode {episode}, which \
                                     no earlier {} message gave",
                                        Topic::Memory.name()
                                    ))
                                },
                            ),
                        };
                    [
                        version(msg.memory_version)?,
                        version(msg.memory_after_version)?,
                    ]
                };
                let mut record = msg.into_record(memories);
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
            Topic::Memory if !self.inline_memories => {
                let msg: MemoryMsgIn = super::finite::from_slice(data).map_err(parse_error)?;
                if open != Some(msg.episode) {
                    return Err(bad(format!(
                        "a memory of episode {} while {}",
                        msg.episode,
                        open_text(open)
                    )));
                }
                if msg.version as usize != self.versions.len() {
                    return Err(bad(format!(
                        "memory version {} of episode {}, where version {} comes next",
                        msg.version,
                        msg.episode,
                        self.versions.len()
                    )));
                }
                let memory = Arc::new(msg.memory);
                if self.initial_version == Some(msg.version)
                    && let Some(e) = self.episodes.last_mut()
                {
                    e.meta.initial_memory = Some(Arc::clone(&memory));
                }
                self.versions.push(memory);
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

/// `memory` shared with the last inline memory when equal to it.
fn share_inline(last: &mut Option<Arc<Memory>>, memory: Memory) -> Arc<Memory> {
    let shared = match last.as_ref() {
        Some(l) if **l == memory => Arc::clone(l),
        _ => Arc::new(memory),
    };
    *last = Some(Arc::clone(&shared));
    shared
}

/// A chunk record whose CRC is 0: its position among the file's chunks (from 0) and the byte
/// offset of its record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct NoChunkCrc {
    index: u64,
    offset: u64,
}

/// Walks the top-level records of an MCAP file as its bytes are read (magic, then opcode, length
/// and body) and checks the CRC field of every chunk's header, up to the data section's end.
#[derive(Debug, Default)]
struct ChunkScan {
    /// Bytes seen so far.
    offset: u64,
    state: Scan,
    /// The part of a record's opcode and length, or of a chunk header, read so far.
    pending: Vec<u8>,
    /// Where the record being read starts.
    record_start: u64,
    chunks: u64,
}

#[derive(Debug, Clone, Copy, Default)]
enum Scan {
    /// In the leading magic.
    #[default]
    Magic,
    /// Reading a record's opcode and length.
    Record,
    /// Reading a chunk's header up to its CRC; the chunk record's length.
    ChunkHeader { len: u64 },
    /// Skipping the rest of a record.
    Skip { left: u64 },
    /// Past the data section (no chunks come after it).
    Done,
}

/// A chunk header's fields up to and including `uncompressed_crc`: message start and end time,
/// uncompressed size (u64 each), then the CRC (u32).
const CHUNK_CRC_END: usize = 28;
/// The MCAP magic's length, and the chunk and data-end opcodes.
const MAGIC_LEN: usize = 8;
const OP_CHUNK: u8 = 0x06;
const OP_DATA_END: u8 = 0x0f;

impl ChunkScan {
    fn feed(&mut self, mut bytes: &[u8]) -> Result<(), NoChunkCrc> {
        while !bytes.is_empty() {
            match self.state {
                Scan::Done => return Ok(()),
                Scan::Magic => {
                    let n = self.take(&mut bytes, MAGIC_LEN);
                    if n == MAGIC_LEN {
                        self.pending.clear();
                        self.state = Scan::Record;
                        self.record_start = self.offset;
                    }
                }
                Scan::Record => {
                    if self.take(&mut bytes, 9) == 9 {
                        let opcode = self.pending[0];
                        let mut len = [0u8; 8];
                        len.copy_from_slice(&self.pending[1..9]);
                        let len = u64::from_le_bytes(len);
                        self.pending.clear();
                        self.state = match opcode {
                            OP_CHUNK => Scan::ChunkHeader { len },
                            OP_DATA_END => Scan::Done,
                            _ => Scan::Skip { left: len },
                        };
                        if let Scan::Skip { left: 0 } = self.state {
                            self.next_record();
                        }
                    }
                }
                Scan::ChunkHeader { len } => {
                    let want = CHUNK_CRC_END.min(usize::try_from(len).unwrap_or(usize::MAX));
                    if self.take(&mut bytes, want) == want {
                        let chunk = NoChunkCrc {
                            index: self.chunks,
                            offset: self.record_start,
                        };
                        // A chunk too short to hold a CRC is left to the MCAP reader to refuse.
                        if want == CHUNK_CRC_END && self.pending[24..28] == [0, 0, 0, 0] {
                            return Err(chunk);
                        }
                        self.chunks += 1;
                        self.pending.clear();
                        self.state = Scan::Skip {
                            left: len - want as u64,
                        };
                        if len == want as u64 {
                            self.next_record();
                        }
                    }
                }
                Scan::Skip { left } => {
                    let n = left.min(bytes.len() as u64);
                    bytes = &bytes[n as usize..];
                    self.offset += n;
                    if n == left {
                        self.next_record();
                    } else {
                        self.state = Scan::Skip { left: left - n };
                    }
                }
            }
        }
        Ok(())
    }

    /// Moves up to `want - pending.len()` bytes from `bytes` into `pending`; returns its length.
    fn take(&mut self, bytes: &mut &[u8], want: usize) -> usize {
        let n = want.saturating_sub(self.pending.len()).min(bytes.len());
        self.pending.extend_from_slice(&bytes[..n]);
        *bytes = &bytes[n..];
        self.offset += n as u64;
        self.pending.len()
    }

    fn next_record(&mut self) {
        self.state = Scan::Record;
        self.record_start = self.offset;
    }
}

fn open_text(open: Option<u32>) -> String {
    match open {
        Some(i) => format!("episode {i} is open"),
        None => "no episode is open".into(),
    }
}
