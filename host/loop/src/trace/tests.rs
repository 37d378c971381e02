//! Round trips, Foxglove's shapes, and every kind of bad file. The record builders are shared
//! with the replay tests.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use hymes_runtime::types::Value as MemoryValue;
use hymes_runtime::types::{
    Binding, Chunk, Constraint, Evidence, GripperState, Judgment, Keypoint, Memory, Observation,
    Proprio, Stage, Steps, Target, Term, TermKind, Vec3, Verification, VlmVerdict,
};
use serde_json::Value;

use super::*;
use crate::oracle::{OracleDecision, StageJudge};
use crate::pace::{PaceConfig, PaceDecision};
use crate::protocol::VlmProtocol;
use crate::record::{
    EpisodeMeta, EpisodeOutcome, Identity, LoopSettings, Mode, QueryRecord, RunMeta, StepRecord,
};
use crate::vlm::{VlmAnswer, VlmErrorModel};
use hymes_env::PerceptionConfig;

/// A fresh scratch directory for one test.
pub(crate) fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hymes-trace-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

pub(crate) fn run_meta() -> RunMeta {
    RunMeta {
        hymes_version: "0.1.0".into(),
        mode: Mode::Hymes,
        policy: Identity {
            name: "arena-policy".into(),
            digest: "ab".repeat(32),
        },
        program: Some(Identity {
            name: "counting.wasm".into(),
            digest: "cd".repeat(32),
        }),
        judge: StageJudge::Pace,
        settings: LoopSettings {
            execute_steps: 5,
            guidance: [1.0, 10.0, 0.5],
            pace: PaceConfig::default(),
            vlm_every: 3,
            prompt: crate::config::Prompt::Task,
            stage_choice: crate::config::StageChoice::Memory,
            vlm: VlmProtocol::Simulated {
                model: VlmErrorModel::default(),
            },
            perception: PerceptionConfig::exact(),
            physics: hymes_env::PhysicsVariation::Varied,
            vote: crate::protocol::VOTE.into(),
            safety_envelope: crate::protocol::SAFETY_ENVELOPE.into(),
        },
    }
}

fn v(x: f64, y: f64, z: f64) -> Vec3 {
    Vec3 { x, y, z }
}

pub(crate) fn observation(step: u32, ee_z: f64) -> Observation {
    Observation {
        step,
        time_s: f64::from(step) * 0.1,
        proprio: Proprio {
            joints_rad: vec![0.1, -0.2, 0.3, 0.4, 0.05],
            ee_position: v(0.22, 0.06, ee_z),
            gripper: 0.1,
        },
        keypoints: vec![Keypoint {
            name: "button".into(),
            position: v(0.22, 0.06, 0.02),
            visible: true,
            confidence: 0.9,
        }],
        cue: (step == 0).then(|| "press 2 times".into()),
    }
}

fn stage(name: &str) -> Stage {
    Stage {
        name: name.into(),
        instruction: "press the button".into(),
        constraint: Constraint {
            terms: vec![
                Term {
                    kind: TermKind::Reach(Target::Keypoint("button".into())),
                    weight: 1.0,
                    steps: Steps::Last,
                },
                Term {
                    kind: TermKind::Gripper(GripperState::Closed),
                    weight: 0.1,
                    steps: Steps::All,
                },
            ],
            custom: None,
        },
        verify: Verification {
            question: Some("Is the button pressed down right now?".into()),
            rule: Vec::new(),
            k: 2,
            w: 3,
        },
    }
}

pub(crate) fn memory(active: u32) -> Memory {
    Memory {
        plan: vec![stage("press 1"), stage("press 2")],
        active,
        bindings: Vec::new(),
        counters: Vec::new(),
        latches: Vec::new(),
    }
}

pub(crate) fn episode_meta(index: u32) -> EpisodeMeta {
    EpisodeMeta {
        index,
        task: "real-button-count".into(),
        category: "counting".into(),
        instruction: "press the button twice".into(),
        seed: u64::from(index) + 7,
        mode: Mode::Hymes,
        stages: vec!["press 1".into(), "press 2".into()],
        first_observation: observation(0, 0.15),
        initial_memory: Some(Arc::new(memory(0))),
    }
}

/// Evidence at `step`: the latest proprioception at height `ee_z`, one executed chunk, and a VLM
/// verdict when `vlm` is set.
pub(crate) fn evidence(step: u32, ee_z: f64, vlm: Option<(&str, bool)>) -> Evidence {
    let obs = observation(step, ee_z);
    Evidence {
        step,
        proprio: vec![obs.proprio.clone(); 3],
        chunks: vec![Chunk {
            horizon: 2,
            dim: 6,
            values: vec![0.25; 12],
        }],
        keypoints: obs.keypoints,
        vlm: vlm.map(|(question, done)| VlmVerdict {
            question: question.into(),
            asked_at: step.saturating_sub(1),
            done,
            confidence: 1.0,
        }),
    }
}

/// A step with a query, moving `before` to `after` (an event when they differ).
pub(crate) fn step(control_step: u32, before: &Memory, after: &Memory, ee_z: f64) -> StepRecord {
    let event = before.active != after.active;
    StepRecord {
        control_step,
        arena_step: (control_step + 1) * 5,
        time_s: f64::from(control_step + 1) * 0.1,
        executed: vec![0.1; 6 * 5],
        sampled: (0..6 * 50).map(|i| f64::from(i) * 1e-3).collect(),
        envelope: "passed".into(),
        joints: vec![0.1, -0.2, 0.3, 0.4, 0.05, 0.7],
        ee_position: [0.22, 0.06, ee_z],
        gripper: 0.1,
        memory: Some(Arc::new(before.clone())),
        constraint: Some(Arc::new(before.plan[0].constraint.clone())),
        constraint_value: Some(-0.012_345_678_9),
        lambda: Some(0.3),
        query: Some(QueryRecord {
            evidence: evidence(control_step, ee_z, None),
            judgment: Judgment {
                done: event,
                proprio: event,
                reason: "rule".into(),
            },
            vlm_asked: Some("Is the button pressed down right now?".into()),
            vlm_answers: vec![VlmAnswer {
                asked_step: control_step,
                asked_at: control_step * 4,
                answered_step: control_step + 10,
                stage: before.active,
                question: "Is the button pressed down right now?".into(),
                done: None,
                confidence: 0.0,
                note: "simulated".into(),
            }],
            decision: PaceDecision {
                judgment: event,
                event,
                yes: u32::from(event),
                k: 1,
                w: 1,
            },
        }),
        event,
        memory_after: Some(Arc::new(after.clone())),
        observation: observation(control_step + 1, ee_z),
        truth: vec![("press 1".into(), event), ("press 2".into(), false)],
        truth_now: vec![event, false],
        oracle: event.then_some(OracleDecision {
            scorer_stage: 0,
            completed: true,
            holds: true,
            judgment: true,
            yes: 1,
            event: true,
        }),
        frame: control_step
            .is_multiple_of(2)
            .then(|| vec![0x89, b'P', b'N', b'G', 0, 1, 2, 255]),
    }
}

pub(crate) fn outcome(index: u32, steps: &[StepRecord]) -> EpisodeOutcome {
    EpisodeOutcome {
        index,
        task: "real-button-count".into(),
        category: "counting".into(),
        seed: u64::from(index) + 7,
        mode: Mode::Hymes,
        csr: 0.5,
        tsr: 0.0,
        stages: vec![("press 1".into(), true), ("press 2".into(), false)],
        memory_stage: None,
        control_steps: steps.len() as u32,
        arena_steps: steps.len() as u32 * 5,
        ended: "step limit".into(),
        failure: None,
        transitions: vec![(1, "press 1".into())],
        fuel_peak: 12345,
        episode_fuel: 0,
        memory_peak: 1 << 20,
        held_chunks: 0,
        clamped_chunks: 1,
        digest: "ef".repeat(32),
    }
}

/// Steps 0..n of an episode that leaves stage 0 at step 1.
pub(crate) fn steps(n: u32) -> Vec<StepRecord> {
    (0..n)
        .map(|i| {
            let before = memory(u32::from(i > 1));
            let after = memory(u32::from(i >= 1));
            step(i, &before, &after, 0.1 - f64::from(i) * 0.01)
        })
        .collect()
}

/// Write `episodes` (each with an outcome unless cut) to `path`.
pub(crate) fn write(path: &Path, episodes: &[RecordedEpisode]) -> TraceSummary {
    let mut w = TraceWriter::create(path, &run_meta()).expect("create");
    for e in episodes {
        w.begin_episode(&e.meta).expect("begin");
        for s in &e.steps {
            w.step(s).expect("step");
        }
        if let Some(o) = &e.outcome {
            w.end_episode(o).expect("end");
        }
    }
    w.finish().expect("finish")
}

fn episode(index: u32, n: u32) -> RecordedEpisode {
    let steps = steps(n);
    RecordedEpisode {
        meta: episode_meta(index),
        outcome: Some(outcome(index, &steps)),
        steps,
    }
}

#[test]
fn records_read_back_equal() {
    let dir = scratch("round-trip");
    let path = dir.join("run.mcap");
    let episodes = vec![episode(0, 6), episode(1, 3)];
    let summary = write(&path, &episodes);
    assert_eq!(summary.episodes, 2);
    assert_eq!(summary.steps, 9);
    assert!(summary.bytes > 0);
    let trace = TraceReader::open(&path).expect("read");
    assert_eq!(trace.run, run_meta());
    assert_eq!(trace.episodes, episodes);
    let recovered = TraceReader::recover(&path).expect("recover");
    assert!(recovered.damage.is_none());
    assert_eq!(recovered.trace, trace);
}

#[test]
fn non_finite_numbers_read_back_as_they_were() {
    let dir = scratch("nan");
    let path = dir.join("run.mcap");
    let mut e = episode(0, 1);
    e.steps[0].sampled = vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1.5];
    e.steps[0].constraint_value = Some(f64::NAN);
    e.steps[0].envelope = "held: NaN in the chunk".into();
    write(&path, std::slice::from_ref(&e));
    let trace = TraceReader::open(&path).expect("read");
    let s = &trace.episodes[0].steps[0];
    assert!(s.sampled[0].is_nan());
    assert_eq!(s.sampled[1..], [f64::INFINITY, f64::NEG_INFINITY, 1.5]);
    assert!(s.constraint_value.is_some_and(f64::is_nan));
}

#[test]
fn non_finite_numbers_deep_inside_a_step_read_back_as_they_were() {
    // A sensor's NaN in an observation, a program's infinities in its memory and constraint:
    // serde_json alone would write null and the trace would not read back.
    let dir = scratch("nan-deep");
    let path = dir.join("run.mcap");
    let mut e = episode(0, 1);
    let step = &mut e.steps[0];
    step.observation.proprio.joints_rad[2] = f64::NAN;
    step.observation.keypoints[0].position.z = f64::NEG_INFINITY;
    step.observation.keypoints[0].confidence = f32::NAN;
    let memory = Arc::make_mut(step.memory.as_mut().expect("the fixture has a memory"));
    memory.bindings.push(Binding {
        name: "NaN".into(),
        value: MemoryValue::Number(f64::INFINITY),
    });
    if let Some(c) = step.constraint.as_mut().map(Arc::make_mut) {
        c.terms[0].weight = f64::NAN;
    }
    write(&path, std::slice::from_ref(&e));
    let trace = TraceReader::open(&path).expect("read");
    let s = &trace.episodes[0].steps[0];
    assert!(s.observation.proprio.joints_rad[2].is_nan());
    assert_eq!(s.observation.proprio.joints_rad[3], 0.4);
    assert_eq!(s.observation.keypoints[0].position.z, f64::NEG_INFINITY);
    assert!(s.observation.keypoints[0].confidence.is_nan());
    let binding = &s.memory.as_ref().expect("memory").bindings[0];
    assert_eq!(binding.name, "NaN", "a string stays a string");
    assert!(matches!(binding.value, MemoryValue::Number(x) if x == f64::INFINITY));
    assert!(
        s.constraint.as_ref().expect("constraint").terms[0]
            .weight
            .is_nan()
    );
}

#[test]
fn an_episode_cut_short_has_no_outcome() {
    let dir = scratch("cut");
    let path = dir.join("run.mcap");
    let mut cut = episode(1, 2);
    cut.outcome = None;
    write(&path, &[episode(0, 2), cut.clone()]);
    let trace = TraceReader::open(&path).expect("read");
    assert_eq!(trace.episodes.len(), 2);
    assert!(trace.episodes[0].outcome.is_some());
    assert_eq!(trace.episodes[1], cut);
}

/// Messages of a finished trace: (topic, schema name, schema, encoding, log time, payload).
fn messages(path: &Path) -> Vec<(String, String, Value, u64, Value)> {
    let bytes = std::fs::read(path).expect("read");
    mcap::MessageStream::new(&bytes)
        .expect("stream")
        .map(|m| {
            let m = m.expect("message");
            let schema = m.channel.schema.as_ref().expect("schema");
            assert_eq!(schema.encoding, "jsonschema");
            assert_eq!(m.channel.message_encoding, "json");
            (
                m.channel.topic.clone(),
                schema.name.clone(),
                serde_json::from_slice(&schema.data).expect("schema is JSON"),
                m.log_time,
                serde_json::from_slice(&m.data).expect("payload is JSON"),
            )
        })
        .collect()
}

#[test]
fn foxglove_sees_its_own_schemas() {
    let dir = scratch("foxglove");
    let path = dir.join("run.mcap");
    let episodes = vec![episode(0, 4), episode(1, 2)];
    write(&path, &episodes);
    let all = messages(&path);
    for (topic, name, schema, time, payload) in &all {
        assert!(!schema.to_string().contains("$ref"), "{topic}: {schema}");
        assert_eq!(schema["title"], name.as_str());
        let ts = &payload["timestamp"];
        let ns =
            ts["sec"].as_u64().expect("sec") * 1_000_000_000 + ts["nsec"].as_u64().expect("nsec");
        assert_eq!(ns, *time, "{topic}");
        assert!(payload["episode"].is_u64(), "{topic} carries its episode");
    }
    let topic = |t: &'static str| all.iter().filter(move |m| m.0 == t);
    let joints = topic("/robot/joint_state").next().expect("joint state");
    assert_eq!(joints.1, "foxglove.JointStates");
    let names: Vec<&str> = joints.4["joints"]
        .as_array()
        .expect("joints")
        .iter()
        .map(|j| j["name"].as_str().expect("name"))
        .collect();
    assert_eq!(
        names,
        [
            "shoulder_pan",
            "shoulder_lift",
            "elbow_flex",
            "wrist_flex",
            "wrist_roll",
            "gripper"
        ]
    );
    let tcp = topic("/robot/tcp").next().expect("tcp");
    assert_eq!(tcp.1, "foxglove.PoseInFrame");
    assert_eq!(tcp.4["frame_id"], "base");
    assert_eq!(tcp.4["pose"]["orientation"]["w"], 1.0);
    assert_eq!(
        tcp.4["pose"]["position"]["z"],
        episodes[0].steps[0].ee_position[2]
    );
    let image = topic("/camera/scene").next().expect("image");
    assert_eq!(image.1, "foxglove.CompressedImage");
    assert_eq!(image.4["format"], "png");
    use base64::Engine as _;
    let png = base64::engine::general_purpose::STANDARD
        .decode(image.4["data"].as_str().expect("data"))
        .expect("base64");
    assert_eq!(Some(png), episodes[0].steps[0].frame);
    // Frames only where a step has one; events only where e_t fired, naming the stage left.
    assert_eq!(topic("/camera/scene").count(), 3);
    let events: Vec<_> = topic("/hymes/event").collect();
    assert_eq!(events.len(), 2);
    assert_eq!(events[0].4["stage_left"], "press 1");
    assert_eq!(events[0].4["stage_entered"], "press 2");
    // Episodes are consecutive in log time, a second apart.
    let span = |i: u64| {
        let times: Vec<u64> = all
            .iter()
            .filter(|m| m.4["episode"] == i)
            .map(|m| m.3)
            .collect();
        (times.iter().min().copied(), times.iter().max().copied())
    };
    let ((Some(s0), Some(e0)), (Some(s1), _)) = (span(0), span(1)) else {
        panic!("both episodes have messages");
    };
    assert_eq!(s0, 0);
    assert_eq!(s1, e0 + 1_000_000_000);
    let mut last = 0;
    for m in &all {
        assert!(m.3 >= last, "log time never goes back");
        last = m.3;
    }
    // The run header and one metadata record per episode.
    let bytes = std::fs::read(&path).expect("read");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("has one");
    let names: Vec<&str> = summary
        .metadata_indexes
        .iter()
        .map(|m| m.name.as_str())
        .collect();
    assert_eq!(names, ["hymes.run", "hymes.episode", "hymes.episode"]);
}

#[test]
fn the_writer_refuses_calls_out_of_order() {
    let dir = scratch("order");
    let mut w = TraceWriter::create(dir.join("run.mcap"), &run_meta()).expect("create");
    let s = steps(1).remove(0);
    let e = w.step(&s).unwrap_err();
    assert!(matches!(e, TraceError::Usage { .. }), "{e}");
    assert!(e.to_string().contains("run.mcap"), "{e}");
    assert!(matches!(
        w.end_episode(&outcome(0, &[])),
        Err(TraceError::Usage { .. })
    ));
    w.begin_episode(&episode_meta(0)).expect("begin");
    assert!(matches!(
        w.begin_episode(&episode_meta(1)),
        Err(TraceError::Usage { .. })
    ));
    assert!(matches!(
        w.end_episode(&outcome(3, &[])),
        Err(TraceError::Usage { .. })
    ));
    w.step(&s).expect("a step in the open episode");
    w.end_episode(&outcome(0, &[s])).expect("end");
    w.finish().expect("finish");
}

#[test]
fn a_file_that_cannot_be_created_names_it() {
    let dir = scratch("create");
    let path = dir.join("missing/run.mcap");
    let e = TraceWriter::create(&path, &run_meta()).unwrap_err();
    assert!(matches!(e, TraceError::Io { .. }), "{e}");
    assert!(e.to_string().contains("missing/run.mcap"), "{e}");
}

#[test]
fn a_trace_cut_by_a_crash_recovers_the_episodes_before_it() {
    let dir = scratch("crash");
    let path = dir.join("run.mcap");
    let first = episode(0, 4);
    let second = episode(1, 4);
    let mut w = TraceWriter::create(&path, &run_meta()).expect("create");
    w.begin_episode(&first.meta).expect("begin");
    for s in &first.steps {
        w.step(s).expect("step");
    }
    w.end_episode(first.outcome.as_ref().expect("outcome"))
        .expect("end");
    w.begin_episode(&second.meta).expect("begin");
    // Flushed at the episode boundary: this much is on disk whatever happens next.
    let flushed = std::fs::metadata(&path).expect("len").len();
    for s in &second.steps {
        w.step(s).expect("step");
    }
    w.finish().expect("finish");
    let whole = std::fs::read(&path).expect("read");
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &whole[..flushed as usize + 20]).expect("write");

    let e = TraceReader::open(&cut).unwrap_err();
    assert!(matches!(e, TraceError::Truncated { .. }), "{e}");
    assert!(e.to_string().contains("cut.mcap"), "{e}");
    let recovered = TraceReader::recover(&cut).expect("recover");
    assert!(matches!(
        recovered.damage,
        Some(TraceError::Truncated { .. })
    ));
    let episodes = &recovered.trace.episodes;
    assert_eq!(episodes.len(), 2);
    assert_eq!(episodes[0], first);
    assert_eq!(episodes[1].meta, second.meta);
    assert!(episodes[1].steps.is_empty() && episodes[1].outcome.is_none());
}

#[test]
fn every_truncation_is_an_error_and_never_a_panic() {
    let dir = scratch("truncations");
    let path = dir.join("run.mcap");
    write(&path, &[episode(0, 3), episode(1, 2)]);
    let whole = std::fs::read(&path).expect("read");
    let cut = dir.join("cut.mcap");
    for len in (0..whole.len()).step_by(41).chain([whole.len() - 1]) {
        std::fs::write(&cut, &whole[..len]).expect("write");
        let e = TraceReader::open(&cut).unwrap_err();
        assert!(
            matches!(e, TraceError::Truncated { .. } | TraceError::NotMcap { .. }),
            "cut at {len}: {e}"
        );
        // Whatever is recovered is a prefix of what was written.
        if let Ok(r) = TraceReader::recover(&cut) {
            assert!(r.damage.is_some(), "cut at {len}");
            assert!(r.trace.episodes.len() <= 2);
        }
    }
}

#[test]
fn every_flipped_byte_is_an_error_and_never_a_panic() {
    let dir = scratch("flips");
    let path = dir.join("run.mcap");
    write(&path, &[episode(0, 3), episode(1, 2)]);
    let whole = std::fs::read(&path).expect("read");
    let bad = dir.join("bad.mcap");
    let mut corrupt = 0;
    for at in (0..whole.len()).step_by(13) {
        let mut bytes = whole.clone();
        bytes[at] ^= 0x5a;
        std::fs::write(&bad, &bytes).expect("write");
        let e = TraceReader::open(&bad).unwrap_err();
        assert!(e.to_string().contains("bad.mcap"), "{e}");
        if matches!(e, TraceError::Corrupt { .. }) {
            corrupt += 1;
        }
        let _ = TraceReader::recover(&bad);
    }
    assert!(corrupt > 0, "some flips land in CRC-checked chunks");
}

#[test]
fn a_crc_of_zero_is_refused_not_skipped() {
    let dir = scratch("crc-zero");
    let path = dir.join("run.mcap");
    write(&path, &[episode(0, 3)]);
    let whole = std::fs::read(&path).expect("read");
    TraceReader::open(&path).expect("sound");
    let bad = dir.join("bad.mcap");
    // DataEnd: opcode 0x0f, length 4, then the data section's CRC.
    let data_end = whole
        .windows(9)
        .rposition(|w| w == [0x0f, 4, 0, 0, 0, 0, 0, 0, 0])
        .expect("a DataEnd record");
    let mut bytes = whole.clone();
    bytes[data_end + 9..data_end + 13].fill(0);
    std::fs::write(&bad, &bytes).expect("write");
    let e = TraceReader::open(&bad).unwrap_err();
    assert!(
        e.to_string().contains("the data section has no CRC (0)"),
        "{e}"
    );
    // The footer's summary CRC: its last four bytes, before the 8-byte end magic.
    let mut bytes = whole.clone();
    let end = bytes.len() - 8;
    bytes[end - 4..end].fill(0);
    std::fs::write(&bad, &bytes).expect("write");
    let e = TraceReader::open(&bad).unwrap_err();
    assert!(
        e.to_string().contains("the summary section has no CRC (0)"),
        "{e}"
    );
}

#[test]
fn a_trace_past_the_total_bound_is_refused() {
    let dir = scratch("total-bound");
    let path = dir.join("run.mcap");
    write(&path, &[episode(0, 3), episode(1, 2)]);
    TraceReader::open(&path).expect("sound");
    let e = TraceReader::open_within(&path, 100).unwrap_err();
    assert!(matches!(e, TraceError::Corrupt { .. }), "{e}");
    assert!(
        e.to_string()
            .contains("more than 100 bytes of messages, the most a trace may hold"),
        "{e}"
    );
}

#[test]
fn files_that_are_not_mcap_are_named_so() {
    let dir = scratch("not-mcap");
    for (name, bytes) in [
        ("empty.mcap", Vec::new()),
        ("text.mcap", b"hello, this is not a trace\n".repeat(10)),
        (
            "image.png",
            vec![0x89, b'P', b'N', b'G', 13, 10, 26, 10, 0, 0, 0, 13],
        ),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, bytes).expect("write");
        let e = TraceReader::open(&path).unwrap_err();
        assert!(matches!(e, TraceError::NotMcap { .. }), "{name}: {e}");
        assert!(e.to_string().contains(name), "{e}");
    }
    let e = TraceReader::open(dir.join("absent.mcap")).unwrap_err();
    assert!(matches!(e, TraceError::Io { .. }), "{e}");
}

/// An MCAP written by hand: a run header (when `run` is set), then `(topic, payload)` messages.
fn handmade(path: &Path, run: Option<BTreeMap<String, String>>, messages: &[(&str, &[u8])]) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).expect("create"));
    let mut w = mcap::Writer::new(file).expect("writer");
    if let Some(metadata) = run {
        w.write_metadata(&mcap::records::Metadata {
            name: "hymes.run".into(),
            metadata,
        })
        .expect("metadata");
    }
    let mut channels = BTreeMap::new();
    for (i, (topic, data)) in messages.iter().enumerate() {
        let id = *channels.entry(*topic).or_insert_with(|| {
            let schema = w.add_schema("x", "jsonschema", b"{}").expect("schema");
            w.add_channel(schema, topic, "json", &BTreeMap::new())
                .expect("channel")
        });
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: i as u32,
            log_time: i as u64,
            publish_time: i as u64,
        };
        w.write_to_known_channel(&header, data).expect("message");
    }
    w.finish().expect("finish");
}

fn run_header(format: &str) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("format".to_string(), format.to_string()),
        (
            "json".to_string(),
            serde_json::to_string(&run_meta()).expect("json"),
        ),
    ])
}

fn start_message(index: u32) -> Vec<u8> {
    serde_json::to_vec(&serde_json::json!({
        "episode": index,
        "kind": "start",
        "meta": episode_meta(index),
    }))
    .expect("json")
}

#[test]
fn a_foreign_mcap_is_not_a_trace() {
    let dir = scratch("foreign");
    let path = dir.join("other.mcap");
    handmade(&path, None, &[("/imu", b"{\"x\": 1}")]);
    let e = TraceReader::open(&path).unwrap_err();
    assert!(matches!(e, TraceError::NotATrace { .. }), "{e}");
    assert!(e.to_string().contains("hymes.run"), "{e}");
    // Another trace format is refused by name.
    handmade(&path, Some(run_header("9")), &[]);
    let e = TraceReader::open(&path).unwrap_err();
    assert!(e.to_string().contains("format \"9\""), "{e}");
    // A run header that is not one.
    let mut header = run_header(TRACE_FORMAT);
    header.insert("json".into(), "{\"mode\": 3}".into());
    handmade(&path, Some(header), &[]);
    let e = TraceReader::open(&path).unwrap_err();
    assert!(matches!(e, TraceError::BadMetadata { .. }), "{e}");
}

#[test]
fn a_message_that_does_not_fit_its_schema_names_topic_and_index() {
    let dir = scratch("bad-message");
    let path = dir.join("bad.mcap");
    let start = start_message(0);
    type Case<'a> = (&'a str, Vec<(&'a str, &'a [u8])>, &'a str, u64);
    let cases: [Case<'_>; 5] = [
        (
            "not JSON",
            vec![("/hymes/episode", &start), ("/hymes/step", b"{not json")],
            "/hymes/step",
            0,
        ),
        (
            "a step without its fields",
            vec![
                ("/hymes/episode", &start),
                (
                    "/hymes/step",
                    b"{\"episode\": 0, \"control_step\": \"one\"}",
                ),
            ],
            "/hymes/step",
            0,
        ),
        (
            "a start without its meta",
            vec![("/hymes/episode", b"{\"episode\": 0, \"kind\": \"start\"}")],
            "/hymes/episode",
            0,
        ),
        (
            "an image that is not base64",
            vec![
                ("/hymes/episode", &start),
                (
                    "/camera/scene",
                    b"{\"episode\": 0, \"step\": 0, \"data\": \"***\"}",
                ),
            ],
            "/camera/scene",
            0,
        ),
        (
            "a view of an episode that never started",
            vec![
                ("/hymes/episode", &start),
                ("/robot/tcp", b"{\"episode\": 0}"),
                ("/robot/tcp", b"{\"episode\": 4}"),
            ],
            "/robot/tcp",
            1,
        ),
    ];
    for (what, messages, topic, index) in cases {
        handmade(&path, Some(run_header(TRACE_FORMAT)), &messages);
        match TraceReader::open(&path) {
            Err(TraceError::BadMessage {
                topic: t, index: i, ..
            }) if t == topic && i == index => {}
            other => panic!("{what}: expected a bad {topic} message {index}, got {other:?}"),
        }
    }
}

#[test]
fn a_memory_is_written_once_per_change() {
    let dir = scratch("once-per-change");
    let path = dir.join("run.mcap");
    let episodes = vec![episode(0, 6), episode(1, 3)];
    write(&path, &episodes);
    let all = messages(&path);
    let of = |topic: &'static str| all.iter().filter(move |m| m.0 == topic).map(|m| &m.4);
    // Per episode: s_1 (stage 0) and the one memory an update changed (stage 1, at step 1), not
    // two memories in each of its steps.
    let versions: Vec<(u64, u64, u64)> = of("/hymes/memory")
        .map(|m| {
            let n = |k: &str| m[k].as_u64().expect(k);
            (n("episode"), n("version"), n("step"))
        })
        .collect();
    assert_eq!(versions, [(0, 0, 0), (0, 1, 1), (1, 0, 0), (1, 1, 1)]);
    for m in of("/hymes/memory") {
        assert_eq!(m["memory"]["active"], m["version"], "{m}");
    }
    let refs: Vec<(u64, u64)> = of("/hymes/step")
        .filter(|s| s["episode"] == 0)
        .map(|s| {
            assert!(s.get("memory").is_none() && s.get("memory_after").is_none());
            let n = |k: &str| s[k].as_u64().expect(k);
            (n("memory_version"), n("memory_after_version"))
        })
        .collect();
    assert_eq!(refs, [(0, 0), (0, 1), (1, 1), (1, 1), (1, 1), (1, 1)]);
    // The episode's header refers to s_1 instead of carrying it.
    let start = of("/hymes/episode").next().expect("a start");
    assert!(start["meta"]["initial_memory"].is_null(), "{start}");
    assert_eq!(start["initial_memory_version"], 0);
    // Read back: the same records, the steps of one version sharing one memory.
    let trace = TraceReader::open(&path).expect("read");
    assert_eq!(trace.episodes, episodes);
    let e = &trace.episodes[0];
    let shared = |a: &Option<Arc<Memory>>, b: &Option<Arc<Memory>>| {
        Arc::ptr_eq(a.as_ref().expect("a"), b.as_ref().expect("b"))
    };
    assert!(shared(&e.meta.initial_memory, &e.steps[0].memory));
    assert!(shared(&e.steps[0].memory, &e.steps[1].memory));
    assert!(shared(&e.steps[1].memory_after, &e.steps[5].memory_after));
    assert!(!shared(&e.steps[1].memory, &e.steps[1].memory_after));
}

#[test]
fn a_memory_reverting_or_missing_is_written_as_it_comes() {
    // Records the loop did not make: a memory going back to an earlier one is a new version, a
    // step without a memory refers to none, an episode without s_1 has no version 0 from init.
    let dir = scratch("versions");
    let path = dir.join("run.mcap");
    let mut e = episode(0, 4);
    e.meta.initial_memory = None;
    e.steps[2].memory = Some(Arc::new(memory(0)));
    e.steps[2].memory_after = Some(Arc::new(memory(0)));
    e.steps[3].memory = None;
    write(&path, std::slice::from_ref(&e));
    let all = messages(&path);
    let memories = all.iter().filter(|m| m.0 == "/hymes/memory").count();
    // steps: m0 -> m0, m0 -> m1, m0 -> m0, none -> m1: versions m0, m1, m0, m1.
    assert_eq!(memories, 4);
    let trace = TraceReader::open(&path).expect("read");
    assert_eq!(trace.episodes, vec![e]);
}

#[test]
fn a_step_refers_only_to_memories_that_came_before_it() {
    let dir = scratch("bad-version");
    let path = dir.join("bad.mcap");
    let start = start_message(0);
    let mut step: Value = serde_json::to_value(&steps(1)[0]).expect("json");
    step["episode"] = 0.into();
    let map = step.as_object_mut().expect("an object");
    map.remove("memory");
    map.remove("memory_after");
    map.remove("frame");
    map.insert("memory_version".into(), 0.into());
    map.insert("memory_after_version".into(), 0.into());
    let step = serde_json::to_vec(&step).expect("json");
    let memory_message = |version: u32| {
        serde_json::to_vec(&serde_json::json!({
            "episode": 0, "step": 0, "version": version, "memory": memory(0),
        }))
        .expect("json")
    };
    let (v0, v1) = (memory_message(0), memory_message(1));
    // Sound: version 0, then the step.
    handmade(
        &path,
        Some(run_header(TRACE_FORMAT)),
        &[
            ("/hymes/episode", &start),
            ("/hymes/memory", &v0),
            ("/hymes/step", &step),
        ],
    );
    let trace = TraceReader::open(&path).expect("sound");
    assert_eq!(trace.episodes[0].steps[0].memory, Some(Arc::new(memory(0))));
    type Case<'a> = (&'a str, Vec<(&'a str, &'a [u8])>, &'a str, &'a str);
    let cases: [Case<'_>; 2] = [
        (
            "a step before its memory",
            vec![("/hymes/episode", &start), ("/hymes/step", &step)],
            "/hymes/step",
            "memory version 0 of episode 0, which no earlier /hymes/memory message gave",
        ),
        (
            "a version out of order",
            vec![("/hymes/episode", &start), ("/hymes/memory", &v1)],
            "/hymes/memory",
            "memory version 1 of episode 0, where version 0 comes next",
        ),
    ];
    for (what, messages, topic, reason) in cases {
        handmade(&path, Some(run_header(TRACE_FORMAT)), &messages);
        match TraceReader::open(&path) {
            Err(e @ TraceError::BadMessage { .. }) if e.to_string().contains(reason) => {
                assert!(e.to_string().contains(topic), "{what}: {e}");
            }
            other => panic!("{what}: expected a bad {topic} message, got {other:?}"),
        }
    }
}

/// `episode` as trace format 2 wrote it: its start with s_1 inline, per step a `/hymes/memory`
/// view with both memories and the step with both inline, its end.
fn format_2_messages(e: &RecordedEpisode) -> Vec<(&'static str, Vec<u8>)> {
    let json = |v: Value| serde_json::to_vec(&v).expect("json");
    let i = e.meta.index;
    let mut out = vec![(
        "/hymes/episode",
        json(serde_json::json!({ "episode": i, "kind": "start", "meta": e.meta })),
    )];
    for s in &e.steps {
        out.push((
            "/hymes/memory",
            json(serde_json::json!({
                "episode": i, "step": s.control_step, "before": s.memory, "after": s.memory_after,
            })),
        ));
        let mut step = serde_json::to_value(s).expect("json");
        step["episode"] = i.into();
        step["step"] = s.control_step.into();
        step["has_frame"] = false.into();
        if let Some(map) = step.as_object_mut() {
            map.remove("frame");
        }
        out.push(("/hymes/step", json(step)));
    }
    out.push((
        "/hymes/episode",
        json(serde_json::json!({ "episode": i, "kind": "end", "outcome": e.outcome })),
    ));
    out
}

#[test]
fn a_format_2_trace_reads_with_its_memories_inline() {
    let dir = scratch("format-2");
    let path = dir.join("old.mcap");
    let mut e = episode(0, 5);
    for s in &mut e.steps {
        s.frame = None;
    }
    let messages = format_2_messages(&e);
    let messages: Vec<(&str, &[u8])> = messages.iter().map(|(t, m)| (*t, &m[..])).collect();
    handmade(&path, Some(run_header("2")), &messages);
    let trace = TraceReader::open(&path).expect("format 2 reads");
    assert_eq!(trace.episodes, vec![e]);
    // Equal inline memories of consecutive steps are kept once.
    let steps = &trace.episodes[0].steps;
    let (a, b) = (steps[3].memory.as_ref(), steps[4].memory.as_ref());
    assert!(Arc::ptr_eq(a.expect("a"), b.expect("b")));
    // The same messages under format 3 do not pass for it: its steps refer to versions.
    handmade(&path, Some(run_header(TRACE_FORMAT)), &messages);
    let e = TraceReader::open(&path).unwrap_err();
    assert!(matches!(e, TraceError::BadMessage { .. }), "{e}");
}

#[test]
fn episodes_written_as_they_finish_read_back_in_index_order() {
    let dir = scratch("completion-order");
    let path = dir.join("run.mcap");
    // Episode 0 was the slow one: it finished last.
    let written = vec![episode(2, 2), episode(1, 3), episode(0, 4)];
    write(&path, &written);
    let trace = TraceReader::open(&path).expect("read");
    let indexes: Vec<u32> = trace.episodes.iter().map(|e| e.meta.index).collect();
    assert_eq!(indexes, [0, 1, 2]);
    let mut expected = written;
    expected.reverse();
    assert_eq!(trace.episodes, expected);
}

/// (offset, length) of every chunk record of a finished trace, in file order.
fn chunks(bytes: &[u8]) -> Vec<(usize, usize)> {
    let summary = mcap::Summary::read(bytes)
        .expect("summary")
        .expect("has one");
    let mut out: Vec<(usize, usize)> = summary
        .chunk_indexes
        .iter()
        .map(|c| (c.chunk_start_offset as usize, c.chunk_length as usize))
        .collect();
    out.sort_unstable();
    out
}

#[test]
fn a_chunk_without_a_crc_is_refused_by_name_and_recovery_stops_before_it() {
    let dir = scratch("chunk-crc-zero");
    let path = dir.join("run.mcap");
    write(&path, &[episode(0, 3), episode(1, 3)]);
    let whole = std::fs::read(&path).expect("read");
    let all = chunks(&whole);
    let &(last, len) = all.last().expect("chunks");
    let index = all.len() - 1;
    // The chunk record: opcode, length (9 bytes), then start, end and uncompressed size (24
    // bytes), then its CRC. Zero it: the chunk's bytes are as written, but nothing checks them.
    let crc = last + 9 + 24;
    assert_ne!(whole[crc..crc + 4], [0, 0, 0, 0]);
    let mut bytes = whole.clone();
    bytes[crc..crc + 4].fill(0);
    let bad = dir.join("bad.mcap");
    std::fs::write(&bad, &bytes).expect("write");
    let named = format!("chunk {index} (the record at byte {last}) has no CRC (0)");
    let e = TraceReader::open(&bad).unwrap_err();
    assert!(matches!(e, TraceError::Corrupt { .. }), "{e}");
    assert!(e.to_string().contains(&named), "{e}");
    // A crash's leftovers end after that chunk, so no data section CRC covers it: recovery keeps
    // what came before the chunk and nothing of it (the second episode's steps and end).
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..last + len]).expect("write");
    let recovered = TraceReader::recover(&cut).expect("recover");
    let damage = recovered.damage.expect("damage").to_string();
    assert!(damage.contains(&named), "{damage}");
    let episodes = &recovered.trace.episodes;
    assert_eq!(episodes.len(), 2);
    assert_eq!(episodes[0], episode(0, 3));
    assert!(episodes[1].steps.is_empty() && episodes[1].outcome.is_none());
    // The same cut with the CRC in place recovers the second episode whole.
    std::fs::write(&cut, &whole[..last + len]).expect("write");
    let recovered = TraceReader::recover(&cut).expect("recover");
    assert_eq!(recovered.trace.episodes[1], episode(1, 3));
}

#[test]
fn an_mcap_written_without_chunk_crcs_is_refused() {
    // Sound otherwise (its data section CRC covers the chunks as written): still unchecked.
    let dir = scratch("no-chunk-crcs");
    let path = dir.join("other.mcap");
    let file = std::io::BufWriter::new(std::fs::File::create(&path).expect("create"));
    let mut w = mcap::WriteOptions::new()
        .calculate_chunk_crcs(false)
        .create(file)
        .expect("writer");
    w.write_metadata(&mcap::records::Metadata {
        name: "hymes.run".into(),
        metadata: run_header(TRACE_FORMAT),
    })
    .expect("metadata");
    let schema = w.add_schema("x", "jsonschema", b"{}").expect("schema");
    let channel = w
        .add_channel(schema, "/hymes/episode", "json", &BTreeMap::new())
        .expect("channel");
    let header = mcap::records::MessageHeader {
        channel_id: channel,
        sequence: 0,
        log_time: 0,
        publish_time: 0,
    };
    w.write_to_known_channel(&header, &start_message(0))
        .expect("message");
    w.finish().expect("finish");
    let e = TraceReader::open(&path).unwrap_err();
    assert!(matches!(e, TraceError::Corrupt { .. }), "{e}");
    assert!(e.to_string().contains("chunk 0 (the record at byte"), "{e}");
    assert!(e.to_string().contains("has no CRC (0)"), "{e}");
}
