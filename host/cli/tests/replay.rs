//! `hymes replay` on traces the trace writer wrote: the recording program found next to its trace
//! reproduces the transitions (exit 0); another program differs (exit 1, with a warning); a trace
//! or program that cannot be used exits 2 saying why.
//!
//! The traces are recorded here without the policy or the arena: the example counting program
//! judges synthetic evidence of a fingertip that presses a button, lifts and presses again.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use hymes_loop::record::{
    EpisodeMeta, EpisodeOutcome, Identity, LoopSettings, Mode, QueryRecord, RunMeta, StepRecord,
};
use hymes_loop::{LoopConfig, Pace, PaceEvidence, PerceptionConfig, StageJudge, TraceWriter};
use hymes_runtime::types::{Evidence, Observation, Vec3, VlmVerdict};
use hymes_runtime::{Limits, Program, Sandbox, smoke};
use hymes_tests::fixtures;

const INSTRUCTION: &str = "press the button twice";

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("replay_cli")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn hymes(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_hymes"))
        .args(args)
        // Compiled code goes to the tests' own cache, never the user's.
        .env(
            "HYMES_CACHE_DIR",
            PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("code-cache"),
        )
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "hymes panicked: {stderr}");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr,
    )
}

fn load(path: &Path) -> Program {
    let limits = Limits {
        deadline: Duration::from_secs(60),
        ..Limits::default()
    };
    Sandbox::new(limits)
        .unwrap()
        .load(&std::fs::read(path).unwrap())
        .unwrap()
}

fn sha256_hex(bytes: &[u8]) -> String {
    hymes_policy::policy::sha256_hex(bytes)
}

fn run_meta(program: &Path) -> RunMeta {
    RunMeta {
        hymes_version: env!("CARGO_PKG_VERSION").into(),
        mode: Mode::Hymes,
        policy: Identity {
            name: "arena-policy".into(),
            digest: "0".repeat(64),
        },
        program: Some(Identity {
            name: "counting.wasm".into(),
            digest: sha256_hex(&std::fs::read(program).unwrap()),
        }),
        judge: StageJudge::Pace,
        settings: LoopSettings::of(&LoopConfig {
            execute_steps: 4,
            vlm_every: 1,
            perception: PerceptionConfig::exact(),
            ..LoopConfig::default()
        }),
    }
}

/// The fingertip over the button at height `z`.
fn observation(step: u32, z: f64) -> Observation {
    let mut obs = smoke::observation(step);
    obs.proprio.ee_position = Vec3 {
        x: 0.22,
        y: 0.06,
        z,
    };
    obs
}

/// What verify judges at `step`; when the stage asks the VLM, it answers done while pressed.
fn evidence(step: u32, z: f64, question: Option<&str>) -> Evidence {
    let obs = observation(step, z);
    Evidence {
        step,
        proprio: vec![obs.proprio.clone(); 3],
        chunks: Vec::new(),
        keypoints: obs.keypoints,
        vlm: question.map(|q| VlmVerdict {
            question: q.into(),
            asked_at: step.saturating_sub(2),
            done: z < 0.01,
            confidence: 1.0,
        }),
    }
}

/// Hover, press, lift, press, lift (the button's top is at 0.02 m).
fn heights() -> Vec<f64> {
    let mut z = vec![0.12];
    z.extend([0.0; 5]);
    z.extend([0.12; 3]);
    z.extend([0.0; 5]);
    z.extend([0.12; 2]);
    z
}

/// One episode as the loop would record it with `program`.
fn episode(program: &mut Program, run: &RunMeta, index: u32) -> (EpisodeMeta, Vec<StepRecord>) {
    let first_observation = observation(0, 0.12);
    let first = program
        .init(INSTRUCTION, &first_observation)
        .unwrap()
        .clone();
    let meta = EpisodeMeta {
        index,
        task: "real-button-count".into(),
        category: "counting".into(),
        instruction: INSTRUCTION.into(),
        seed: u64::from(index),
        mode: Mode::Hymes,
        stages: first.plan.iter().map(|s| s.name.clone()).collect(),
        first_observation,
        initial_memory: Some(std::sync::Arc::new(first.clone())),
    };
    let mut memory = first;
    let mut pace = Pace::new(run.settings.pace.clone());
    let mut steps = Vec::new();
    for (i, z) in heights().into_iter().enumerate() {
        let i = i as u32;
        let Some(stage) = memory.plan.get(memory.active as usize).cloned() else {
            break;
        };
        let evidence = evidence(i, z, stage.verify.question.as_deref());
        let judgment = program.verify(&evidence).unwrap();
        let decision = pace.judge(
            memory.active,
            stage.verify.k,
            stage.verify.w,
            PaceEvidence::of_query(&stage.verify, judgment.done, &evidence),
        );
        let obs = observation(i + 1, z);
        let next = program.update(decision.event, &obs).unwrap().clone();
        steps.push(StepRecord {
            control_step: i,
            arena_step: (i + 1) * 4,
            time_s: f64::from(i + 1) * 0.1,
            executed: vec![0.0; 24],
            sampled: vec![0.0; 48],
            envelope: "passed".into(),
            joints: vec![0.0; 6],
            ee_position: [0.22, 0.06, z],
            gripper: 0.1,
            memory: Some(std::sync::Arc::new(memory.clone())),
            constraint: Some(std::sync::Arc::new(stage.constraint.clone())),
            constraint_value: Some(-0.01),
            lambda: Some(0.5),
            query: Some(QueryRecord {
                evidence,
                judgment,
                vlm_asked: stage.verify.question.clone(),
                vlm_answers: Vec::new(),
                decision,
            }),
            event: decision.event,
            memory_after: Some(std::sync::Arc::new(next.clone())),
            observation: obs,
            truth: Vec::new(),
            truth_now: Vec::new(),
            oracle: None,
            frame: None,
        });
        memory = next;
    }
    (meta, steps)
}

fn outcome(meta: &EpisodeMeta, steps: &[StepRecord]) -> EpisodeOutcome {
    EpisodeOutcome {
        index: meta.index,
        task: meta.task.clone(),
        category: meta.category.clone(),
        seed: meta.seed,
        mode: meta.mode,
        csr: 1.0,
        tsr: 1.0,
        stages: Vec::new(),
        memory_stage: None,
        control_steps: steps.len() as u32,
        arena_steps: steps.len() as u32 * 4,
        ended: "plan done".into(),
        failure: None,
        transitions: Vec::new(),
        fuel_peak: 0,
        episode_fuel: 0,
        memory_peak: 0,
        held_chunks: 0,
        clamped_chunks: 0,
        digest: String::new(),
    }
}

/// A folder with `trace.mcap` (two episodes recorded by the counting program) and the program
/// as `counting.wasm`; also the control step of the first recorded event.
fn recorded(name: &str) -> (PathBuf, u32) {
    let dir = scratch(name);
    let wasm = dir.join("counting.wasm");
    std::fs::copy(fixtures().path("counting"), &wasm).unwrap();
    let mut program = load(&wasm);
    let run = run_meta(&wasm);
    let mut writer = TraceWriter::create(dir.join("trace.mcap"), &run).unwrap();
    let mut first_event = None;
    for index in 0..2 {
        let (meta, steps) = episode(&mut program, &run, index);
        first_event = first_event.or(steps.iter().find(|s| s.event).map(|s| s.control_step));
        writer.begin_episode(&meta).unwrap();
        for s in &steps {
            writer.step(s).unwrap();
        }
        writer.end_episode(&outcome(&meta, &steps)).unwrap();
    }
    writer.finish().unwrap();
    (dir, first_event.expect("the recording has an event"))
}

fn arg(path: &Path) -> &str {
    path.to_str().unwrap()
}

#[test]
fn the_recording_program_found_next_to_its_trace_replays_the_same_transitions() {
    let (dir, _) = recorded("same");
    let trace = dir.join("trace.mcap");
    let (code, stdout, stderr) = hymes(&["replay", arg(&trace)]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(!stderr.contains("warning"), "{stderr}");
    assert!(
        stdout.contains("episode 0 real-button-count: same transitions (left "),
        "{stdout}"
    );
    assert!(
        stdout.ends_with("2 of 2 episodes replay the same transitions\n"),
        "{stdout}"
    );

    let (code, stdout, _) = hymes(&["replay", arg(&trace), "--json"]);
    assert_eq!(code, 0);
    let json: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(json["matching"], 2);
    assert_eq!(json["program"]["recorded"], true);
    let first = &json["episodes"][0];
    assert_eq!(first["start"], "recorded");
    assert!(first["divergence"].is_null());
    assert_eq!(first["recorded"], first["replayed"]);
    assert!(first["recorded"].as_array().unwrap().len() >= 2);
}

#[test]
fn another_program_differs_at_the_first_recorded_event() {
    let (dir, first_event) = recorded("other");
    let trace = dir.join("trace.mcap");
    let other = fixtures().path("hashmap");
    let (code, stdout, stderr) = hymes(&["replay", arg(&trace), "--program", arg(&other)]);
    assert_eq!(code, 1, "{stdout}{stderr}");
    assert!(
        stderr.contains("warning:")
            && stderr.contains("is not the program that recorded the trace"),
        "{stderr}"
    );
    assert!(
        stdout.contains(&format!(
            "episode 0 real-button-count (from its own init): differs at control step {first_event}: \
             recorded stage 1 "
        )),
        "{stdout}"
    );
    assert!(stdout.contains("  replayed: no transitions\n"), "{stdout}");
    assert!(
        stdout.ends_with("0 of 2 episodes replay the same transitions\n"),
        "{stdout}"
    );
}

#[test]
fn a_replay_that_cannot_run_exits_2_saying_why() {
    let (dir, _) = recorded("cannot");
    let trace = dir.join("trace.mcap");

    let garbage = dir.join("garbage.mcap");
    std::fs::write(&garbage, b"not a trace at all").unwrap();
    let (code, _, stderr) = hymes(&["replay", arg(&garbage)]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("garbage.mcap: not an MCAP file"),
        "{stderr}"
    );

    let not_wasm = dir.join("program.wasm");
    std::fs::write(&not_wasm, b"plain text").unwrap();
    let (code, _, stderr) = hymes(&["replay", arg(&trace), "--program", arg(&not_wasm)]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("program.wasm: malformed component"),
        "{stderr}"
    );

    // The recording program is not where the trace says.
    let alone = scratch("alone");
    std::fs::copy(&trace, alone.join("trace.mcap")).unwrap();
    let (code, _, stderr) = hymes(&["replay", arg(&alone.join("trace.mcap"))]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("recorded by counting.wasm") && stderr.contains("--program"),
        "{stderr}"
    );
}

#[test]
fn a_trace_cut_by_a_crash_replays_with_recover() {
    let (dir, _) = recorded("cut");
    let trace = dir.join("trace.mcap");
    let bytes = std::fs::read(&trace).unwrap();
    std::fs::write(&trace, &bytes[..bytes.len() * 3 / 4]).unwrap();
    let (code, _, stderr) = hymes(&["replay", arg(&trace)]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("truncated") && stderr.contains("--recover"),
        "{stderr}"
    );
    let (code, stdout, stderr) = hymes(&["replay", arg(&trace), "--recover"]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(stderr.contains("warning:"), "{stderr}");
    assert!(
        stdout.contains("episode 0 real-button-count: same transitions"),
        "{stdout}"
    );
}

/// `hymes replay` of the committed trace fixture `file` with today's observe-pick program reads
/// and replays to the end (exit 0 or 1: whether today's program makes the recorded transitions is
/// the program's business, not the reader's).
fn replays_to_the_end(file: &str) {
    let trace = hymes_tests::workspace_root()
        .join("host/loop/tests/fixtures")
        .join(file);
    let program = fixtures().path("observe-pick");
    let (code, stdout, stderr) = hymes(&["replay", arg(&trace), "--program", arg(&program)]);
    assert_ne!(code, 2, "{stdout}{stderr}");
    assert!(stdout.contains("episode 0 real-observe-pick"), "{stdout}");
    assert!(
        stdout.ends_with(" of 1 episodes replay the same transitions\n"),
        "{stdout}{stderr}"
    );
}

#[test]
fn a_trace_of_format_1_replays() {
    // Written before the run header carried the VLM backend and the judge (see the fixture's
    // README); with `--vlm none` its header holds `null` numbers that reader refused.
    replays_to_the_end("format-1-observe-pick-vlm-none.mcap");
}

#[test]
fn a_trace_of_format_2_replays() {
    // Memories inline at every step (see the fixture's README).
    replays_to_the_end("format-2-observe-pick-vlm-none.mcap");
}
