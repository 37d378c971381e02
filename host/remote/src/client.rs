//! One connection to a velocity server: the handshake, the metadata, and one call at a time with
//! its timeout (VELOCITY_PROTOCOL.md).

use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use hymes_policy::motor::CameraNeed;
use hymes_policy::{GripperChannel, TimeConvention};
use rmpv::Value;
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

use crate::codec::{self, Array, CodecError};

/// The protocol this client speaks.
pub const PROTOCOL: &str = "hymes-velocity";
/// Its version.
pub const VERSION: u64 = 1;
/// The largest frame either side sends (VELOCITY_PROTOCOL.md).
pub const MAX_FRAME_BYTES: usize = 64 << 20;

/// How long to wait.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timeouts {
    /// The TCP connection, the handshake and the metadata frame.
    pub connect: Duration,
    /// One request's reply.
    pub request: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        Self {
            connect: Duration::from_secs(10),
            request: Duration::from_secs(10),
        }
    }
}

/// Why a call to the server failed. Each ends the episodes it served as a `policy-server`
/// failure.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RemoteError {
    #[error("cannot connect to {url}: {message}")]
    Connect { url: String, message: String },
    #[error("{url}: wss:// needs TLS, which this hymes does not build in; use ws://")]
    Tls { url: String },
    #[error("no reply to `{what}` within {ms} ms")]
    Timeout { what: String, ms: u64 },
    #[error("the server closed the connection ({what})")]
    Closed { what: String },
    #[error("the server answered `{what}` with error {code}: {message}")]
    Server {
        what: String,
        code: String,
        message: String,
    },
    #[error("the server speaks {found}, this hymes speaks {PROTOCOL} version {VERSION}")]
    Version { found: String },
    #[error("bad metadata from the server: {0}")]
    Metadata(String),
    #[error("bad reply to `{what}`: {reason}")]
    Reply { what: String, reason: String },
    #[error("the connection failed: {0}")]
    Transport(String),
}

/// How the model takes the instruction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prompt {
    Text,
    Tokens,
    None,
}

/// The server's metadata frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Metadata {
    pub model: String,
    pub chunk: usize,
    pub action_dim: usize,
    pub padded_dim: usize,
    pub steps: usize,
    pub time: TimeConvention,
    pub action_space: String,
    /// Per real action dimension: a = x std + mean.
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
    pub images: Vec<CameraNeed>,
    pub state_dim: usize,
    pub prompt: Prompt,
    pub max_batch: usize,
    pub max_prefixes: usize,
    /// Metres per action unit of an `ee-delta` server's position columns (optional: `None`
    /// when the server sends none).
    pub delta_scale_m: Option<f64>,
    /// The gripper column and its closed and open values (optional).
    pub gripper: Option<GripperChannel>,
}

/// A number of a metadata map, integer or float.
fn number(value: &Value) -> Option<f64> {
    match value {
        Value::F32(v) => Some(f64::from(*v)),
        Value::F64(v) => Some(*v),
        Value::Integer(i) => i.as_f64(),
        _ => None,
    }
}

/// The optional `delta_scale_m`: finite, positive, at most 1 m per unit.
fn delta_scale(map: &Value) -> Result<Option<f64>, RemoteError> {
    let Some(value) = codec::get(map, "delta_scale_m").filter(|v| !v.is_nil()) else {
        return Ok(None);
    };
    match number(value) {
        Some(s) if s.is_finite() && s > 0.0 && s <= 1.0 => Ok(Some(s)),
        Some(s) => Err(RemoteError::Metadata(format!(
            "`delta_scale_m` is {s}, expected metres per action unit in (0, 1]"
        ))),
        None => Err(RemoteError::Metadata(format!(
            "`delta_scale_m` is {value}, not a number"
        ))),
    }
}

/// The optional `gripper`: `{"index": i < action_dim, "closed": c, "open": o}`, c and o finite
/// and different.
fn gripper(map: &Value, action_dim: usize) -> Result<Option<GripperChannel>, RemoteError> {
    let Some(value) = codec::get(map, "gripper").filter(|v| !v.is_nil()) else {
        return Ok(None);
    };
    let bad = |s: String| RemoteError::Metadata(s);
    if !value.is_map() {
        return Err(bad("`gripper` is not a map of index, closed, open".into()));
    }
    let index = codec::get_u64(value, "index").map_err(|e| bad(format!("gripper: {e}")))?;
    if index >= action_dim as u64 {
        return Err(bad(format!(
            "`gripper.index` is {index}, outside the {action_dim} action columns"
        )));
    }
    let end = |key: &str| -> Result<f64, RemoteError> {
        match codec::get(value, key).map(|v| (v, number(v))) {
            Some((_, Some(x))) if x.is_finite() => Ok(x),
            Some((_, Some(x))) => Err(bad(format!("`gripper.{key}` is {x}, not finite"))),
            Some((v, None)) => Err(bad(format!("`gripper.{key}` is {v}, not a number"))),
            None => Err(bad(format!("`gripper.{key}` is missing"))),
        }
    };
    let (closed, open) = (end("closed")?, end("open")?);
    if closed == open {
        return Err(bad(format!(
            "`gripper.closed` and `gripper.open` are both {open}: they must differ"
        )));
    }
    Ok(Some(GripperChannel {
        index: index as usize,
        closed,
        open,
    }))
}

impl Metadata {
    /// Reads and checks a metadata map.
    pub fn parse(map: &Value) -> Result<Self, RemoteError> {
        let m = |e: CodecError| RemoteError::Metadata(e.to_string());
        let bad = |s: String| RemoteError::Metadata(s);
        if codec::get_str(map, "type").map_err(m)? != "metadata" {
            return Err(bad("the first frame is not `metadata`".into()));
        }
        let protocol = codec::get_str(map, "protocol").map_err(m)?;
        let version = codec::get_u64(map, "version").map_err(m)?;
        if protocol != PROTOCOL || version != VERSION {
            return Err(RemoteError::Version {
                found: format!("{protocol} version {version}"),
            });
        }
        let size = |key: &str, max: u64| -> Result<usize, RemoteError> {
            let v = codec::get_u64(map, key).map_err(m)?;
            if v == 0 || v > max {
                return Err(bad(format!("`{key}` is {v}, expected 1..={max}")));
            }
            Ok(v as usize)
        };
        let chunk = size("chunk", 4096)?;
        let action_dim = size("action_dim", 1024)?;
        let padded_dim = size("padded_dim", 1024)?;
        if padded_dim < action_dim {
            return Err(bad(format!(
                "`padded_dim` {padded_dim} is below `action_dim` {action_dim}"
            )));
        }
        let steps = size("steps", 1000)?;
        let time = match codec::get_str(map, "time").map_err(m)? {
            "noise-at-one" => TimeConvention::NoiseAtOne,
            "noise-at-zero" => TimeConvention::NoiseAtZero,
            other => return Err(bad(format!("unknown time convention {other:?}"))),
        };
        let action_space = codec::get_str(map, "action_space").map_err(m)?.to_string();
        let norm = codec::get(map, "normalization")
            .ok_or_else(|| bad("`normalization` is missing".into()))?;
        let vector = |key: &str| -> Result<Vec<f32>, RemoteError> {
            let a = codec::get_array(norm, key).map_err(m)?;
            let v = a
                .to_f32()
                .ok_or_else(|| bad(format!("normalization.{key} is not <f4")))?;
            if v.len() != action_dim || v.iter().any(|x| !x.is_finite()) {
                return Err(bad(format!(
                    "normalization.{key} must be {action_dim} finite numbers"
                )));
            }
            Ok(v)
        };
        let (mean, std) = (vector("mean")?, vector("std")?);
        if std.iter().any(|s| *s <= 0.0) {
            return Err(bad("normalization.std must be positive".into()));
        }
        let images = match codec::get(map, "images") {
            Some(Value::Array(cams)) => cams
                .iter()
                .map(|c| {
                    let dim = |key| -> Result<u32, RemoteError> {
                        match codec::get_u64(c, key).map_err(m)? {
                            v @ 1..=4096 => Ok(v as u32),
                            v => Err(bad(format!("camera {key} {v} is out of 1..=4096"))),
                        }
                    };
                    Ok(CameraNeed {
                        name: codec::get_str(c, "name").map_err(m)?.to_string(),
                        width: dim("width")?,
                        height: dim("height")?,
                    })
                })
                .collect::<Result<Vec<_>, _>>()?,
            _ => return Err(bad("`images` is not a list".into())),
        };
        let state_dim = codec::get_u64(map, "state_dim").map_err(m)? as usize;
        if state_dim > 4096 {
            return Err(bad(format!("`state_dim` {state_dim} is too large")));
        }
        let prompt = match codec::get_str(map, "prompt").map_err(m)? {
            "text" => Prompt::Text,
            "tokens" => Prompt::Tokens,
            "none" => Prompt::None,
            other => return Err(bad(format!("unknown prompt kind {other:?}"))),
        };
        Ok(Self {
            model: printable(codec::get_str(map, "model").map_err(m)?, 200),
            chunk,
            action_dim,
            padded_dim,
            steps,
            time,
            action_space,
            mean,
            std,
            images,
            state_dim,
            prompt,
            max_batch: size("max_batch", 1 << 16)?,
            max_prefixes: size("max_prefixes", 1 << 16)?,
            delta_scale_m: delta_scale(map)?,
            gripper: gripper(map, action_dim)?,
        })
    }
}

/// The observation batch a `prefix` request carries.
#[derive(Debug, Clone, Default)]
pub struct PrefixRequest {
    pub batch: usize,
    /// One per `metadata.images`: batch x height x width x 3 bytes.
    pub images: Vec<(String, Array)>,
    /// batch x state_dim.
    pub state: Vec<f32>,
    pub prompts: Vec<String>,
}

type Socket = WebSocketStream<MaybeTlsStream<TcpStream>>;

/// A live connection, on a current-thread runtime of its own (calls block the caller).
#[derive(Debug)]
pub struct Connection {
    runtime: tokio::runtime::Runtime,
    socket: Socket,
    seq: u64,
    timeouts: Timeouts,
    pub metadata: Metadata,
}

impl Connection {
    /// Connects, completes the handshake and reads the metadata frame.
    pub fn connect(url: &str, timeouts: Timeouts) -> Result<Self, RemoteError> {
        if url.starts_with("wss://") {
            return Err(RemoteError::Tls { url: url.into() });
        }
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .enable_time()
            .build()
            .map_err(|e| RemoteError::Transport(format!("cannot start the runtime: {e}")))?;
        let config = WebSocketConfig::default()
            .max_message_size(Some(MAX_FRAME_BYTES))
            .max_frame_size(Some(MAX_FRAME_BYTES));
        let connect_err = |message: String| RemoteError::Connect {
            url: url.into(),
            message,
        };
        let (socket, metadata) = runtime.block_on(async {
            let connecting = tokio_tungstenite::connect_async_with_config(url, Some(config), false);
            let (mut socket, _) = tokio::time::timeout(timeouts.connect, connecting)
                .await
                .map_err(|_| connect_err(format!("no handshake within {:?}", timeouts.connect)))?
                .map_err(|e| connect_err(e.to_string()))?;
            let first = tokio::time::timeout(timeouts.connect, read_frame(&mut socket))
                .await
                .map_err(|_| RemoteError::Timeout {
                    what: "metadata".into(),
                    ms: timeouts.connect.as_millis() as u64,
                })??;
            let map =
                codec::from_bytes(&first).map_err(|e| RemoteError::Metadata(e.to_string()))?;
            Ok::<_, RemoteError>((socket, Metadata::parse(&map)?))
        })?;
        Ok(Self {
            runtime,
            socket,
            seq: 0,
            timeouts,
            metadata,
        })
    }

    /// Sends one request and reads its reply: a map of type `reply`, with this request's seq.
    fn call(
        &mut self,
        what: &str,
        reply: &str,
        mut fields: Vec<(&str, Value)>,
    ) -> Result<Value, RemoteError> {
        self.seq += 1;
        let seq = self.seq;
        fields.insert(0, ("seq", Value::from(seq)));
        fields.insert(0, ("type", Value::from(what)));
        let bytes = codec::to_bytes(&codec::message(fields));
        let timeout = self.timeouts.request;
        let socket = &mut self.socket;
        let started = std::time::Instant::now();
        let frame = self.runtime.block_on(async {
            tokio::time::timeout(timeout, async {
                socket
                    .send(Message::Binary(bytes.into()))
                    .await
                    .map_err(|e| transport(what, e))?;
                read_frame(socket).await
            })
            .await
            .map_err(|_| RemoteError::Timeout {
                what: what.into(),
                ms: timeout.as_millis() as u64,
            })?
        })?;
        let bad = |reason: String| RemoteError::Reply {
            what: what.into(),
            reason,
        };
        let round_trip = started.elapsed();
        let map = codec::from_bytes(&frame).map_err(|e| bad(e.to_string()))?;
        let model_ms = codec::get(&map, "model_ms").and_then(rmpv::Value::as_f64);
        crate::totals::add(what, round_trip, model_ms);
        let kind = codec::get_str(&map, "type").map_err(|e| bad(e.to_string()))?;
        if kind == "error" {
            return Err(RemoteError::Server {
                what: what.into(),
                code: printable(codec::get_str(&map, "code").unwrap_or("?"), 64),
                message: printable(codec::get_str(&map, "message").unwrap_or(""), 512),
            });
        }
        if kind != reply {
            return Err(bad(format!("type `{kind}`, expected `{reply}`")));
        }
        match codec::get_u64(&map, "seq") {
            Ok(s) if s == seq => Ok(map),
            Ok(s) => Err(bad(format!("seq {s}, expected {seq}"))),
            Err(e) => Err(bad(e.to_string())),
        }
    }

    /// Conditions the model on a batch of observations; returns the prefix id.
    pub fn prefix(&mut self, request: &PrefixRequest) -> Result<u64, RemoteError> {
        let m = &self.metadata;
        let mut fields = vec![(
            "images",
            Value::Map(
                request
                    .images
                    .iter()
                    .map(|(name, a)| (Value::from(name.as_str()), a.to_value()))
                    .collect(),
            ),
        )];
        if m.state_dim > 0 {
            fields.push((
                "state",
                Array::f32(vec![request.batch, m.state_dim], &request.state).to_value(),
            ));
        }
        if m.prompt == Prompt::Text {
            fields.push((
                "prompt",
                Value::Array(
                    request
                        .prompts
                        .iter()
                        .map(|p| Value::from(p.as_str()))
                        .collect(),
                ),
            ));
        }
        let reply = self.call("prefix", "prefix", fields)?;
        codec::get_u64(&reply, "prefix").map_err(|e| RemoteError::Reply {
            what: "prefix".into(),
            reason: e.to_string(),
        })
    }

    /// v(x, t) for a batch, `x` batch x chunk x padded_dim.
    pub fn velocity(
        &mut self,
        prefix: u64,
        x: &[f32],
        t: &[f32],
        out: &mut [f32],
    ) -> Result<(), RemoteError> {
        let shape = self.chunk_shape(t.len());
        let reply = self.call(
            "velocity",
            "velocity",
            vec![
                ("prefix", Value::from(prefix)),
                ("x", Array::f32(shape.clone(), x).to_value()),
                ("t", Array::f32(vec![t.len()], t).to_value()),
            ],
        )?;
        read_chunk(&reply, "velocity", "v", &shape, out)
    }

    /// The model's own integration of `noise` (batch x chunk x padded_dim), unsteered.
    pub fn sample(
        &mut self,
        prefix: u64,
        noise: &[f32],
        batch: usize,
    ) -> Result<Vec<f32>, RemoteError> {
        let shape = self.chunk_shape(batch);
        let reply = self.call(
            "sample",
            "chunk",
            vec![
                ("prefix", Value::from(prefix)),
                ("noise", Array::f32(shape.clone(), noise).to_value()),
            ],
        )?;
        let mut out = vec![0.0; noise.len()];
        read_chunk(&reply, "sample", "actions", &shape, &mut out)?;
        Ok(out)
    }

    /// Frees a prefix.
    pub fn release(&mut self, prefix: u64) -> Result<(), RemoteError> {
        self.call("release", "released", vec![("prefix", Value::from(prefix))])
            .map(|_| ())
    }

    fn chunk_shape(&self, batch: usize) -> Vec<usize> {
        vec![batch, self.metadata.chunk, self.metadata.padded_dim]
    }
}

/// The chunk array `key` of a reply, checked for shape, dtype and finite numbers, into `out`.
fn read_chunk(
    reply: &Value,
    what: &str,
    key: &str,
    shape: &[usize],
    out: &mut [f32],
) -> Result<(), RemoteError> {
    let bad = |reason: String| RemoteError::Reply {
        what: what.into(),
        reason,
    };
    let a = codec::get_array(reply, key).map_err(|e| bad(e.to_string()))?;
    if a.shape != shape {
        return Err(bad(format!(
            "`{key}` has shape {:?}, expected {shape:?}",
            a.shape
        )));
    }
    let v = a
        .to_f32()
        .ok_or_else(|| bad(format!("`{key}` is {}, expected <f4", a.dtype.name())))?;
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(bad(format!("`{key}` holds a non-finite number at {i}")));
    }
    out.copy_from_slice(&v);
    Ok(())
}

fn transport(what: &str, e: tokio_tungstenite::tungstenite::Error) -> RemoteError {
    use tokio_tungstenite::tungstenite::Error as E;
    use tokio_tungstenite::tungstenite::error::ProtocolError;
    match e {
        E::ConnectionClosed
        | E::AlreadyClosed
        | E::Protocol(ProtocolError::ResetWithoutClosingHandshake) => {
            RemoteError::Closed { what: what.into() }
        }
        E::Io(io) => RemoteError::Closed {
            what: format!("{what}: {io}"),
        },
        other => RemoteError::Transport(format!("{what}: {other}")),
    }
}

/// The next binary frame (pings answered by tungstenite, pongs skipped).
async fn read_frame(socket: &mut Socket) -> Result<Vec<u8>, RemoteError> {
    loop {
        match socket.next().await {
            Some(Ok(Message::Binary(b))) => return Ok(b.to_vec()),
            Some(Ok(Message::Ping(_) | Message::Pong(_) | Message::Frame(_))) => {}
            Some(Ok(Message::Text(t))) => {
                return Err(RemoteError::Reply {
                    what: "frame".into(),
                    reason: format!(
                        "a text frame, not a binary one: {}",
                        printable(t.as_str(), 300)
                    ),
                });
            }
            Some(Ok(Message::Close(_))) | None => {
                return Err(RemoteError::Closed {
                    what: "reading a reply".into(),
                });
            }
            Some(Err(e)) => return Err(transport("reading a reply", e)),
        }
    }
}

/// What a server wrote, safe to print: control characters, the invisible ones that reorder
/// text, and a leading `::` or `##` (a CI runner's workflow commands) escaped as `\u{..}`; cut
/// to about `max_bytes`, saying so. A server's words reach terminals, logs and reports.
pub fn printable(text: &str, max_bytes: usize) -> String {
    let mut out = String::new();
    let leading = text.len() - text.trim_start().len();
    let annotation = text[leading..].starts_with("::") || text[leading..].starts_with("##");
    for (at, c) in text.char_indices() {
        if out.len() >= max_bytes {
            out.push_str(&format!("... ({} bytes cut)", text.len() - at));
            break;
        }
        let invisible = matches!(c, '\u{200b}'..='\u{200f}' | '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}' | '\u{feff}');
        if c.is_control() || invisible || (annotation && at == leading) {
            out.push_str(&format!("\\u{{{:x}}}", u32::from(c)));
        } else {
            out.push(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_servers_words_are_printed_escaped_and_cut() {
        let hostile = "\u{1b}]0;owned\u{7}\r\n::error::forged\u{202e}";
        let shown = printable(hostile, 512);
        assert!(!shown.chars().any(char::is_control), "{shown:?}");
        assert_eq!(
            shown,
            "\\u{1b}]0;owned\\u{7}\\u{d}\\u{a}::error::forged\\u{202e}"
        );
        assert_eq!(printable("  ::error::x", 64), "  \\u{3a}:error::x");
        assert_eq!(printable("##vso[task]", 64), "\\u{23}#vso[task]");
        let long = printable(&"a".repeat(2000), 100);
        assert!(
            long.starts_with(&"a".repeat(100)) && long.ends_with("(1900 bytes cut)"),
            "{long}"
        );
    }

    /// A well-formed metadata map with `key` replaced by `value`.
    fn metadata_with(key: &str, value: Value) -> Value {
        let mut pairs = vec![
            ("type", Value::from("metadata")),
            ("protocol", Value::from(PROTOCOL)),
            ("version", Value::from(VERSION)),
            ("model", Value::from("test")),
            ("chunk", Value::from(50u64)),
            ("action_dim", Value::from(6u64)),
            ("padded_dim", Value::from(32u64)),
            ("steps", Value::from(10u64)),
            ("time", Value::from("noise-at-one")),
            ("action_space", Value::from("joint-positions")),
            (
                "normalization",
                codec::message(vec![
                    ("mean", Array::f32(vec![6], &[0.0; 6]).to_value()),
                    ("std", Array::f32(vec![6], &[1.0; 6]).to_value()),
                ]),
            ),
            ("images", Value::Array(vec![])),
            ("state_dim", Value::from(6u64)),
            ("prompt", Value::from("text")),
            ("max_batch", Value::from(8u64)),
            ("max_prefixes", Value::from(4u64)),
        ];
        for pair in &mut pairs {
            if pair.0 == key {
                pair.1 = value.clone();
            }
        }
        codec::message(pairs)
    }

    #[test]
    fn good_metadata_parses() {
        let m = Metadata::parse(&metadata_with("model", Value::from("x"))).expect("parses");
        assert_eq!((m.chunk, m.action_dim, m.padded_dim), (50, 6, 32));
        assert_eq!(m.time, TimeConvention::NoiseAtOne);
        assert_eq!((m.delta_scale_m, m.gripper), (None, None), "both optional");
    }

    /// LIBERO's convention: 1 cm a unit, column 6 the gripper, +1 closed, -1 open.
    fn libero_gripper() -> Value {
        codec::message(vec![
            ("index", Value::from(6u64)),
            ("closed", Value::F64(1.0)),
            ("open", Value::from(-1i64)),
        ])
    }

    #[test]
    fn the_ee_delta_convention_parses() {
        let mut map = metadata_with("action_dim", Value::from(7u64));
        if let Value::Map(pairs) = &mut map {
            pairs.push((Value::from("delta_scale_m"), Value::F64(0.01)));
            pairs.push((Value::from("gripper"), libero_gripper()));
        }
        let map = {
            let mut m = map;
            if let Value::Map(pairs) = &mut m {
                for (k, v) in pairs.iter_mut() {
                    if k.as_str() == Some("normalization") {
                        *v = codec::message(vec![
                            ("mean", Array::f32(vec![7], &[0.0; 7]).to_value()),
                            ("std", Array::f32(vec![7], &[1.0; 7]).to_value()),
                        ]);
                    }
                }
            }
            m
        };
        let m = Metadata::parse(&map).expect("parses");
        assert_eq!(m.delta_scale_m, Some(0.01));
        assert_eq!(
            m.gripper,
            Some(GripperChannel {
                index: 6,
                closed: 1.0,
                open: -1.0
            })
        );
    }

    #[test]
    fn a_bad_ee_delta_convention_is_refused_naming_the_field() {
        let gripper = |index: u64, closed: Value, open: Value| {
            codec::message(vec![
                ("index", Value::from(index)),
                ("closed", closed),
                ("open", open),
            ])
        };
        for (key, value, says) in [
            ("delta_scale_m", Value::F64(0.0), "`delta_scale_m` is 0"),
            (
                "delta_scale_m",
                Value::F64(-0.01),
                "`delta_scale_m` is -0.01",
            ),
            (
                "delta_scale_m",
                Value::F64(f64::NAN),
                "`delta_scale_m` is NaN",
            ),
            ("delta_scale_m", Value::F64(2.0), "in (0, 1]"),
            ("delta_scale_m", Value::from("1cm"), "not a number"),
            ("gripper", Value::from(6u64), "`gripper` is not a map"),
            (
                "gripper",
                gripper(6, Value::F64(1.0), Value::F64(-1.0)),
                "`gripper.index` is 6, outside the 6 action columns",
            ),
            (
                "gripper",
                gripper(5, Value::F64(f64::INFINITY), Value::F64(-1.0)),
                "`gripper.closed` is inf",
            ),
            (
                "gripper",
                gripper(5, Value::F64(1.0), Value::from("open")),
                "`gripper.open`",
            ),
            (
                "gripper",
                gripper(5, Value::F64(1.0), Value::F64(1.0)),
                "must differ",
            ),
            (
                "gripper",
                codec::message(vec![
                    ("index", Value::from(5u64)),
                    ("open", Value::F64(1.0)),
                ]),
                "`gripper.closed` is missing",
            ),
        ] {
            let mut map = metadata_with("model", Value::from("x"));
            if let Value::Map(pairs) = &mut map {
                pairs.push((Value::from(key), value));
            }
            let e = Metadata::parse(&map).expect_err(says);
            assert!(e.to_string().contains(says), "{key}: {e}");
        }
    }

    #[test]
    fn bad_metadata_is_refused_naming_what_is_wrong() {
        let std = codec::message(vec![
            ("mean", Array::f32(vec![6], &[0.0; 6]).to_value()),
            (
                "std",
                Array::f32(vec![6], &[1.0, 1.0, 0.0, 1.0, 1.0, 1.0]).to_value(),
            ),
        ]);
        for (key, value, says) in [
            ("version", Value::from(2u64), "hymes-velocity version 2"),
            ("protocol", Value::from("other"), "other version 1"),
            ("type", Value::from("prefix"), "is not `metadata`"),
            ("padded_dim", Value::from(4u64), "below `action_dim` 6"),
            ("chunk", Value::from(0u64), "`chunk` is 0"),
            ("time", Value::from("backwards"), "unknown time convention"),
            ("prompt", Value::from("speech"), "unknown prompt kind"),
            ("normalization", std, "std must be positive"),
            ("images", Value::from(3u64), "`images` is not a list"),
        ] {
            let e = Metadata::parse(&metadata_with(key, value)).expect_err(key);
            assert!(e.to_string().contains(says), "{key}: {e}");
        }
    }
}
