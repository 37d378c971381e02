//! Topics, their JSON Schemas and the message payloads. Foxglove's well-known schemas are written
//! out here in the shape its JSON Schema files give them (optional fields we never fill left out),
//! plus the `episode` and `step` fields every hymes payload carries. Nothing uses `$ref`: a nested
//! type is spelled out where it occurs.

use std::sync::Arc;

use hymes_runtime::types::{Constraint, Memory, Observation};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::oracle::OracleDecision;
use crate::record::{EpisodeMeta, EpisodeOutcome, QueryRecord, StepRecord};

/// A trace's topics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Topic {
    JointState,
    Tcp,
    Camera,
    Chunk,
    Memory,
    Constraint,
    Pace,
    Event,
    Truth,
    Episode,
    Step,
}

impl Topic {
    pub(super) const ALL: [Topic; 11] = [
        Topic::JointState,
        Topic::Tcp,
        Topic::Camera,
        Topic::Chunk,
        Topic::Memory,
        Topic::Constraint,
        Topic::Pace,
        Topic::Event,
        Topic::Truth,
        Topic::Episode,
        Topic::Step,
    ];

    pub(super) fn name(self) -> &'static str {
        match self {
            Topic::JointState => "/robot/joint_state",
            Topic::Tcp => "/robot/tcp",
            Topic::Camera => "/camera/scene",
            Topic::Chunk => "/hymes/chunk",
            Topic::Memory => "/hymes/memory",
            Topic::Constraint => "/hymes/constraint",
            Topic::Pace => "/hymes/pace",
            Topic::Event => "/hymes/event",
            Topic::Truth => "/hymes/truth",
            Topic::Episode => "/hymes/episode",
            Topic::Step => "/hymes/step",
        }
    }

    pub(super) fn from_name(name: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.name() == name)
    }

    pub(super) fn schema_name(self) -> &'static str {
        match self {
            Topic::JointState => "foxglove.JointStates",
            Topic::Tcp => "foxglove.PoseInFrame",
            Topic::Camera => "foxglove.CompressedImage",
            Topic::Chunk => "hymes.Chunk",
            Topic::Memory => "hymes.Memory",
            Topic::Constraint => "hymes.Constraint",
            Topic::Pace => "hymes.Pace",
            Topic::Event => "hymes.Event",
            Topic::Truth => "hymes.Truth",
            Topic::Episode => "hymes.Episode",
            Topic::Step => "hymes.Step",
        }
    }

    /// The topic's JSON Schema.
    pub(super) fn schema(self) -> Value {
        let (description, mut properties, required): (&str, Value, &[&str]) = match self {
            Topic::JointState => (
                "The SO-101's joints (radians) and its jaw after the step's execution.",
                json!({
                    "joints": {
                        "type": "array",
                        "description": "Joint states",
                        "items": {
                            "title": "foxglove.JointState",
                            "type": "object",
                            "properties": {
                                "name": { "type": "string", "description": "Joint name" },
                                "position": { "type": "number", "description": "Joint position, radians" }
                            },
                            "required": ["name"]
                        }
                    }
                }),
                &["timestamp", "joints"],
            ),
            Topic::Tcp => (
                "The tool centre point after the step's execution (position only).",
                json!({
                    "frame_id": { "type": "string", "description": "Frame of reference" },
                    "pose": {
                        "title": "foxglove.Pose",
                        "type": "object",
                        "properties": {
                            "position": {
                                "title": "foxglove.Vector3",
                                "type": "object",
                                "properties": { "x": number(), "y": number(), "z": number() },
                                "required": ["x", "y", "z"]
                            },
                            "orientation": {
                                "title": "foxglove.Quaternion",
                                "type": "object",
                                "properties": { "x": number(), "y": number(), "z": number(), "w": number() },
                                "required": ["x", "y", "z", "w"]
                            }
                        },
                        "required": ["position", "orientation"]
                    }
                }),
                &["timestamp", "frame_id", "pose"],
            ),
            Topic::Camera => (
                "A frame of the scene after the step's execution.",
                json!({
                    "frame_id": { "type": "string", "description": "Frame of reference for the image" },
                    "data": { "type": "string", "contentEncoding": "base64", "description": "Compressed image data" },
                    "format": { "type": "string", "description": "Image format" }
                }),
                &["timestamp", "frame_id", "data", "format"],
            ),
            Topic::Chunk => (
                "The sampled action chunk and what the safety envelope let through.",
                json!({
                    "sampled": numbers("The whole sampled chunk before the envelope, rows of six"),
                    "executed": numbers("The executed commands after the envelope, rows of six (five joints, then the jaw)"),
                    "envelope": { "type": "string", "description": "passed, clamped N, or held: reason" }
                }),
                &["sampled", "executed", "envelope"],
            ),
            Topic::Memory => (
                "The program's memory, once per change: s_1 from init (version 0), then each memory an update made that differs from the one before. Steps refer to it by version.",
                json!({
                    "version": { "type": "integer", "minimum": 0, "description": "Counts the episode's memories from 0 (s_1)" },
                    "memory": memory_schema()
                }),
                &["version", "memory"],
            ),
            Topic::Constraint => (
                "R_t as the program selected it, its value on the executed sample, lambda_t.",
                json!({
                    "constraint": nullable(constraint_schema()),
                    "value": nullable(number()),
                    "lambda": nullable(number())
                }),
                &[],
            ),
            Topic::Pace => (
                "One PACE query: the evidence verify judged, its judgment, VLM traffic and the vote.",
                json!({ "query": query_schema() }),
                &["query"],
            ),
            Topic::Event => (
                "The stage event e_t fired and the program's memory moved on.",
                json!({
                    "stage_left": { "type": ["string", "null"], "description": "Name of the stage active at s_t" },
                    "stage_index": { "type": ["integer", "null"], "description": "rho_t" },
                    "stage_entered": { "type": ["string", "null"], "description": "Name of the stage active at s_{t+1}, null once the plan is done" },
                    "judged_by": { "type": "string", "enum": ["pace", "oracle"], "description": "Who decided the event: PACE's vote or the oracle judge" }
                }),
                &[],
            ),
            Topic::Truth => (
                "The scorer's ground-truth stage verdicts after the step's execution.",
                json!({
                    "stages": {
                        "type": "array",
                        "items": {
                            "type": "object",
                            "properties": {
                                "name": { "type": "string" },
                                "done": { "type": "boolean", "description": "Complete, in order (latched)" },
                                "holds": { "type": ["boolean", "null"], "description": "Its check holds now" }
                            }
                        }
                    }
                }),
                &["stages"],
            ),
            Topic::Episode => (
                "An episode's header (kind start) or its outcome (kind end).",
                json!({
                    "kind": { "type": "string", "enum": ["start", "end"] },
                    "meta": { "type": ["object", "null"], "description": "EpisodeMeta: task, instruction, seed, stages, o_1 (s_1 is on /hymes/memory)" },
                    "initial_memory_version": { "type": ["integer", "null"], "description": "The /hymes/memory version of s_1; null for the baseline or when init failed" },
                    "outcome": { "type": ["object", "null"], "description": "EpisodeOutcome: CSR, TSR, transitions, failure, digest" }
                }),
                &["kind"],
            ),
            Topic::Step => (
                "The whole step record replay reads back (its frame is on /camera/scene). Any number, at any depth, may be one of the strings NaN, inf, -inf.",
                json!({
                    "control_step": integer(),
                    "arena_step": integer(),
                    "time_s": lossless(),
                    "executed": { "type": "array", "items": lossless() },
                    "sampled": { "type": "array", "items": lossless() },
                    "envelope": { "type": "string" },
                    "joints": { "type": "array", "items": lossless() },
                    "ee_position": { "type": "array", "items": lossless(), "minItems": 3, "maxItems": 3 },
                    "gripper": lossless(),
                    "memory_version": { "type": ["integer", "null"], "description": "s_t: its version on /hymes/memory" },
                    "constraint": nullable(constraint_schema()),
                    "constraint_value": nullable(lossless()),
                    "lambda": nullable(lossless()),
                    "query": nullable(query_schema()),
                    "event": { "type": "boolean" },
                    "memory_after_version": { "type": ["integer", "null"], "description": "s_{t+1}: its version on /hymes/memory" },
                    "observation": observation_schema(),
                    "truth": { "type": "array", "items": { "type": "array", "description": "[stage name, done]" } },
                    "truth_now": { "type": "array", "items": { "type": "boolean" }, "description": "Whether each truth stage's check holds now" },
                    "oracle": { "type": ["object", "null"], "description": "OracleDecision: the oracle judge's verdict on the active stage, when it decided e_t" },
                    "has_frame": { "type": "boolean", "description": "A frame for this step is on /camera/scene" }
                }),
                &[
                    "control_step",
                    "arena_step",
                    "time_s",
                    "observation",
                    "event",
                ],
            ),
        };
        let Some(map) = properties.as_object_mut() else {
            return Value::Null;
        };
        map.insert("timestamp".into(), time_schema());
        map.insert(
            "episode".into(),
            json!({ "type": "integer", "minimum": 0, "description": "hymes: episode index in the run" }),
        );
        if self != Topic::Episode {
            map.insert(
                "step".into(),
                json!({ "type": "integer", "minimum": 0, "description": "hymes: control step in the episode" }),
            );
        }
        let mut required: Vec<&str> = required.to_vec();
        required.push("episode");
        json!({
            "title": self.schema_name(),
            "description": description,
            "type": "object",
            "properties": properties,
            "required": required,
        })
    }
}

fn time_schema() -> Value {
    json!({
        "type": "object",
        "title": "time",
        "properties": {
            "sec": { "type": "integer", "minimum": 0 },
            "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 }
        }
    })
}

fn number() -> Value {
    json!({ "type": "number" })
}

fn integer() -> Value {
    json!({ "type": "integer", "minimum": 0 })
}

fn numbers(description: &str) -> Value {
    json!({ "type": "array", "items": number(), "description": description })
}

/// A number, or a non-finite one as a string.
fn lossless() -> Value {
    json!({ "type": ["number", "string"], "description": "a number; NaN, inf or -inf as a string" })
}

fn nullable(mut schema: Value) -> Value {
    if let Some(ty) = schema.get_mut("type") {
        *ty = json!([ty.clone(), "null"]);
    }
    schema
}

fn vec3_schema() -> Value {
    json!({
        "type": "object",
        "properties": { "x": number(), "y": number(), "z": number() }
    })
}

/// WIT `constraint` as serde writes it (variants externally tagged: `{"Reach": {"Keypoint": "button"}}`).
fn constraint_schema() -> Value {
    json!({
        "type": "object",
        "description": "R_t: the sum of its terms, plus the program's own reward when custom is set",
        "properties": {
            "terms": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "kind": { "description": "Reach, ViaPoint, KeepAbove, Avoid or Gripper, externally tagged" },
                        "weight": number(),
                        "steps": { "description": "All, Last, {First: n} or {Range: {start, end}}" }
                    }
                }
            },
            "custom": {
                "type": ["object", "null"],
                "properties": {
                    "key": { "type": "string" },
                    "params": { "type": "array", "items": number() },
                    "weight": number()
                }
            }
        }
    })
}

/// WIT `memory`: s_t = (plan, rho_t, B_t, N_t, F_t).
fn memory_schema() -> Value {
    let named = |value: Value| {
        json!({
            "type": "array",
            "items": { "type": "object", "properties": { "name": { "type": "string" }, "value": value } }
        })
    };
    json!({
        "type": "object",
        "properties": {
            "plan": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "name": { "type": "string" },
                        "instruction": { "type": "string" },
                        "constraint": constraint_schema(),
                        "verify": {
                            "type": "object",
                            "properties": {
                                "question": { "type": ["string", "null"] },
                                "rule": { "type": "array", "description": "proprio checks, externally tagged" },
                                "k": integer(),
                                "w": integer()
                            }
                        }
                    }
                }
            },
            "active": { "type": "integer", "minimum": 0, "description": "rho_t; the plan's length once done" },
            "bindings": named(json!({ "description": "{Text: s}, {Number: x} or {Point: {x, y, z}}" })),
            "counters": named(json!({ "type": "integer" })),
            "latches": named(json!({ "type": "boolean" }))
        }
    })
}

fn proprio_schema() -> Value {
    json!({
        "type": "object",
        "properties": {
            "joints_rad": { "type": "array", "items": number() },
            "ee_position": vec3_schema(),
            "gripper": number()
        }
    })
}

fn keypoints_schema() -> Value {
    json!({
        "type": "array",
        "items": {
            "type": "object",
            "properties": {
                "name": { "type": "string" },
                "position": vec3_schema(),
                "visible": { "type": "boolean" },
                "confidence": number()
            }
        }
    })
}

fn observation_schema() -> Value {
    json!({
        "type": "object",
        "properties": {
            "step": integer(),
            "time_s": number(),
            "proprio": proprio_schema(),
            "keypoints": keypoints_schema(),
            "cue": { "type": ["string", "null"] }
        }
    })
}

fn query_schema() -> Value {
    json!({
        "type": "object",
        "properties": {
            "evidence": {
                "type": "object",
                "properties": {
                    "step": integer(),
                    "proprio": { "type": "array", "items": proprio_schema() },
                    "chunks": {
                        "type": "array",
                        "items": {
                            "type": "object",
                            "properties": {
                                "horizon": integer(),
                                "dim": integer(),
                                "values": { "type": "array", "items": number() }
                            }
                        }
                    },
                    "keypoints": keypoints_schema(),
                    "vlm": {
                        "type": ["object", "null"],
                        "properties": {
                            "question": { "type": "string" },
                            "asked_at": integer(),
                            "done": { "type": "boolean" },
                            "confidence": number()
                        }
                    }
                }
            },
            "judgment": {
                "type": "object",
                "properties": {
                    "done": { "type": "boolean" },
                    "proprio": { "type": "boolean" },
                    "reason": { "type": "string" }
                }
            },
            "vlm_asked": { "type": ["string", "null"] },
            "vlm_answers": { "type": "array", "items": { "type": "object" } },
            "decision": {
                "type": "object",
                "properties": {
                    "judgment": { "type": "boolean" },
                    "event": { "type": "boolean" },
                    "yes": integer(),
                    "k": integer(),
                    "w": integer()
                }
            }
        }
    })
}

/// Log time as Foxglove's `{sec, nsec}`.
#[derive(Debug, Clone, Copy, Serialize)]
pub(super) struct Time {
    sec: u64,
    nsec: u32,
}

impl Time {
    pub(super) fn from_ns(ns: u64) -> Time {
        Time {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// An f64 that survives JSON when it is not finite (serde_json would write null).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct F64(pub(super) f64);

impl Serialize for F64 {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let x = self.0;
        if x.is_finite() {
            s.serialize_f64(x)
        } else if x.is_nan() {
            s.serialize_str("NaN")
        } else if x > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }
}

impl<'de> Deserialize<'de> for F64 {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<F64, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = F64;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a number, or one of the strings NaN, inf, -inf")
            }
            fn visit_f64<E>(self, x: f64) -> Result<F64, E> {
                Ok(F64(x))
            }
            fn visit_i64<E>(self, x: i64) -> Result<F64, E> {
                Ok(F64(x as f64))
            }
            fn visit_u64<E>(self, x: u64) -> Result<F64, E> {
                Ok(F64(x as f64))
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<F64, E> {
                match s {
                    "NaN" => Ok(F64(f64::NAN)),
                    "inf" => Ok(F64(f64::INFINITY)),
                    "-inf" => Ok(F64(f64::NEG_INFINITY)),
                    other => Err(E::invalid_value(serde::de::Unexpected::Str(other), &self)),
                }
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// A borrowed list of [`F64`].
#[derive(Debug, Clone, Copy)]
pub(super) struct F64s<'a>(pub(super) &'a [f64]);

impl Serialize for F64s<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.0.iter().map(|x| F64(*x)))
    }
}

fn unwrap_all(xs: Vec<F64>) -> Vec<f64> {
    xs.into_iter().map(|x| x.0).collect()
}

#[derive(Debug, Serialize)]
pub(super) struct JointStates<'a> {
    pub(super) timestamp: Time,
    pub(super) joints: Vec<Joint<'a>>,
    pub(super) episode: u32,
    pub(super) step: u32,
}

#[derive(Debug, Serialize)]
pub(super) struct Joint<'a> {
    pub(super) name: &'a str,
    pub(super) position: f64,
}

#[derive(Debug, Serialize)]
pub(super) struct PoseInFrame {
    pub(super) timestamp: Time,
    pub(super) frame_id: &'static str,
    pub(super) pose: Pose,
    pub(super) episode: u32,
    pub(super) step: u32,
}

#[derive(Debug, Serialize)]
pub(super) struct Pose {
    pub(super) position: Xyz,
    pub(super) orientation: Quaternion,
}

#[derive(Debug, Serialize)]
pub(super) struct Xyz {
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) z: f64,
}

#[derive(Debug, Serialize)]
pub(super) struct Quaternion {
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) z: f64,
    pub(super) w: f64,
}

impl Quaternion {
    pub(super) const IDENTITY: Quaternion = Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };
}

#[derive(Debug, Serialize)]
pub(super) struct CompressedImage {
    pub(super) timestamp: Time,
    pub(super) frame_id: &'static str,
    pub(super) data: String,
    pub(super) format: &'static str,
    pub(super) episode: u32,
    pub(super) step: u32,
}

/// What the reader takes from `/camera/scene`.
#[derive(Debug, Deserialize)]
pub(super) struct CompressedImageIn {
    pub(super) episode: u32,
    pub(super) step: u32,
    pub(super) data: String,
}

#[derive(Debug, Serialize)]
pub(super) struct ChunkMsg<'a> {
    pub(super) timestamp: Time,
    pub(super) episode: u32,
    pub(super) step: u32,
    pub(super) sampled: &'a [f64],
    pub(super) executed: &'a [f64],
    pub(super) envelope: &'a str,
}

/// One memory of an episode, written when it first occurs (format 3).
#[derive(Debug, Serialize)]
pub(super) struct MemoryMsg<'a> {
    pub(super) timestamp: Time,
    pub(super) episode: u32,
    /// The control step whose record first refers to it (0 for s_1).
    pub(super) step: u32,
    pub(super) version: u32,
    pub(super) memory: &'a Memory,
}

/// `/hymes/memory` as read back (format 3).
#[derive(Debug, Deserialize)]
pub(super) struct MemoryMsgIn {
    pub(super) episode: u32,
    pub(super) version: u32,
    pub(super) memory: Memory,
}

#[derive(Debug, Serialize)]
pub(super) struct ConstraintMsg<'a> {
    pub(super) timestamp: Time,
    pub(super) episode: u32,
    pub(super) step: u32,
    pub(super) constraint: Option<&'a Constraint>,
    pub(super) value: Option<f64>,
    pub(super) lambda: Option<f64>,
}

#[derive(Debug, Serialize)]
pub(super) struct PaceMsg<'a> {
    pub(super) timestamp: Time,
    pub(super) episode: u32,
    pub(super) step: u32,
    pub(super) query: &'a QueryRecord,
}

#[derive(Debug, Serialize)]
pub(super) struct EventMsg<'a> {
    pub(super) timestamp: Time,
    pub(super) episode: u32,
    pub(super) step: u32,
    pub(super) stage_left: Option<&'a str>,
    pub(super) stage_index: Option<u32>,
    pub(super) stage_entered: Option<&'a str>,
    /// `oracle` when the oracle judge decided the event, else `pace`.
    pub(super) judged_by: &'static str,
}

#[derive(Debug, Serialize)]
pub(super) struct TruthMsg<'a> {
    pub(super) timestamp: Time,
    pub(super) episode: u32,
    pub(super) step: u32,
    pub(super) stages: Vec<StageTruth<'a>>,
}

#[derive(Debug, Serialize)]
pub(super) struct StageTruth<'a> {
    pub(super) name: &'a str,
    pub(super) done: bool,
    pub(super) holds: Option<bool>,
}

#[derive(Debug, Serialize)]
pub(super) struct EpisodeMsg<'a> {
    pub(super) timestamp: Time,
    pub(super) episode: u32,
    pub(super) kind: &'static str,
    pub(super) meta: Option<&'a EpisodeMeta>,
    /// The `/hymes/memory` version of s_1 (format 3; `meta.initial_memory` is then null).
    pub(super) initial_memory_version: Option<u32>,
    pub(super) outcome: Option<&'a EpisodeOutcome>,
}

#[derive(Debug, Deserialize)]
pub(super) struct EpisodeMsgIn {
    pub(super) episode: u32,
    pub(super) kind: String,
    #[serde(default)]
    pub(super) meta: Option<EpisodeMeta>,
    #[serde(default)]
    pub(super) initial_memory_version: Option<u32>,
    #[serde(default)]
    pub(super) outcome: Option<EpisodeOutcome>,
}

/// `/hymes/step` as written: the record's fields by reference, without the frame.
#[derive(Debug, Serialize)]
pub(super) struct StepMsg<'a> {
    timestamp: Time,
    episode: u32,
    step: u32,
    control_step: u32,
    arena_step: u32,
    time_s: F64,
    executed: F64s<'a>,
    sampled: F64s<'a>,
    envelope: &'a str,
    joints: F64s<'a>,
    ee_position: [F64; 3],
    gripper: F64,
    memory_version: Option<u32>,
    constraint: Option<&'a Constraint>,
    constraint_value: Option<F64>,
    lambda: Option<F64>,
    query: Option<&'a QueryRecord>,
    event: bool,
    memory_after_version: Option<u32>,
    observation: &'a Observation,
    truth: &'a [(String, bool)],
    truth_now: &'a [bool],
    oracle: Option<&'a OracleDecision>,
    has_frame: bool,
}

impl<'a> StepMsg<'a> {
    /// `versions`: of s_t and s_{t+1} on `/hymes/memory`, which the writer gave them.
    pub(super) fn new(
        timestamp: Time,
        episode: u32,
        record: &'a StepRecord,
        versions: [Option<u32>; 2],
    ) -> StepMsg<'a> {
        // No `..`: a field added to StepRecord must be added here (and to StepMsgIn).
        let StepRecord {
            control_step,
            arena_step,
            time_s,
            executed,
            sampled,
            envelope,
            joints,
            ee_position,
            gripper,
            memory: _,
            constraint,
            constraint_value,
            lambda,
            query,
            event,
            memory_after: _,
            observation,
            truth,
            truth_now,
            oracle,
            frame,
        } = record;
        StepMsg {
            timestamp,
            episode,
            step: *control_step,
            control_step: *control_step,
            arena_step: *arena_step,
            time_s: F64(*time_s),
            executed: F64s(executed),
            sampled: F64s(sampled),
            envelope,
            joints: F64s(joints),
            ee_position: ee_position.map(F64),
            gripper: F64(*gripper),
            memory_version: versions[0],
            constraint: constraint.as_deref(),
            constraint_value: constraint_value.map(F64),
            lambda: lambda.map(F64),
            query: query.as_ref(),
            event: *event,
            memory_after_version: versions[1],
            observation,
            truth,
            truth_now,
            oracle: oracle.as_ref(),
            has_frame: frame.is_some(),
        }
    }
}

/// `/hymes/step` as read back.
#[derive(Debug, Deserialize)]
pub(super) struct StepMsgIn {
    pub(super) episode: u32,
    control_step: u32,
    arena_step: u32,
    time_s: F64,
    executed: Vec<F64>,
    sampled: Vec<F64>,
    envelope: String,
    joints: Vec<F64>,
    ee_position: [F64; 3],
    gripper: F64,
    /// s_t inline (formats 1 and 2).
    #[serde(default)]
    memory: Option<Memory>,
    /// s_t by version (format 3).
    #[serde(default)]
    pub(super) memory_version: Option<u32>,
    constraint: Option<Constraint>,
    constraint_value: Option<F64>,
    lambda: Option<F64>,
    query: Option<QueryRecord>,
    event: bool,
    #[serde(default)]
    memory_after: Option<Memory>,
    #[serde(default)]
    pub(super) memory_after_version: Option<u32>,
    observation: Observation,
    truth: Vec<(String, bool)>,
    #[serde(default)]
    truth_now: Vec<bool>,
    #[serde(default)]
    oracle: Option<OracleDecision>,
    #[serde(default)]
    pub(super) has_frame: bool,
}

impl StepMsgIn {
    /// The record, without its frame (the reader joins it from `/camera/scene`), with s_t and
    /// s_{t+1} as given (the reader resolves a format-3 step's versions, or shares a format-2
    /// step's inline memories).
    pub(super) fn into_record(self, memories: [Option<Arc<Memory>>; 2]) -> StepRecord {
        let [memory, memory_after] = memories;
        StepRecord {
            control_step: self.control_step,
            arena_step: self.arena_step,
            time_s: self.time_s.0,
            executed: unwrap_all(self.executed),
            sampled: unwrap_all(self.sampled),
            envelope: self.envelope,
            joints: unwrap_all(self.joints),
            ee_position: self.ee_position.map(|x| x.0),
            gripper: self.gripper.0,
            memory,
            constraint: self.constraint.map(Arc::new),
            constraint_value: self.constraint_value.map(|x| x.0),
            lambda: self.lambda.map(|x| x.0),
            query: self.query,
            event: self.event,
            memory_after,
            observation: self.observation,
            truth: self.truth,
            truth_now: self.truth_now,
            oracle: self.oracle,
            frame: None,
        }
    }

    /// The inline memories of a format-1 or format-2 step, s_t and s_{t+1}.
    pub(super) fn take_inline(&mut self) -> [Option<Memory>; 2] {
        [self.memory.take(), self.memory_after.take()]
    }
}
