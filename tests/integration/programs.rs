//! The task programs (plugins/transfer, counting, microwave, observe-pick, put-back, and their
//! first drafts in plugins/drafts) against the arena:
//!
//! - `init` on the arena's first program observation builds exactly the arena's stages, for every
//!   registry task and seed, counts 3 and 4 and three-object transfers, and binds what must be
//!   remembered (the arena's `ground_truth().hidden`);
//! - driven by the arena's expert, with select, verify (PACE's k-of-w vote, a simulated VLM) and
//!   update every control step of 4 arena steps, a program's active stage follows the arena's
//!   (never ahead, a few control steps behind) and its reach target is what the expert goes for.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use hymes_arena::{Arena, Expert, Item, Task, TaskKind, registry};
use hymes_loop::{
    Pace, PaceConfig, PaceEvidence, SimulatedVlm, Vlm, VlmErrorModel, VlmQuery, convert,
};
use hymes_runtime::types::{
    Chunk, Constraint, Evidence, Memory, Target, TermKind, Value, Vec3, VlmVerdict,
};
use hymes_runtime::{Program, Sandbox};
use hymes_tests::fixtures;

/// Arena steps per control step (the host executes the first 4 rows of each chunk).
const EXECUTE: usize = 4;
/// A VLM question every this many control steps (the host loop's default).
const VLM_EVERY: u32 = 2;
/// How far a program may trail the arena on one stage, control steps.
const MAX_LAG: u32 = 16;
/// A reach target must be within this of what the expert goes for, in the table plane, metres.
const TARGET_XY_M: f64 = 0.015;

/// The program family that serves a task.
fn family(task: &Task) -> &'static str {
    match task.kind {
        TaskKind::Transfer { .. } => "transfer",
        TaskKind::Pour { .. } | TaskKind::PressCount { .. } => "counting",
        TaskKind::Microwave { .. } => "microwave",
        TaskKind::ObservePick => "observe-pick",
        TaskKind::PutBack => "put-back",
    }
}

/// The built component of plugins/<family> (or plugins/drafts/<family> when `draft`).
fn component(family: &str, draft: bool) -> PathBuf {
    let dir = fixtures()
        .path("counting")
        .parent()
        .map(PathBuf::from)
        .unwrap_or_default();
    // A target directory shared with another checkout (a symlinked `target`) can hand this test
    // a support library built there, which then builds and loads that checkout's programs.
    let here = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    assert!(
        dir.starts_with(&here),
        "fixtures at {} were not built from this checkout ({}): another checkout shares the target \
         directory; rebuild hymes-tests here",
        dir.display(),
        here.display()
    );
    let suffix = if draft { "_draft" } else { "" };
    dir.join(format!(
        "hymes_plugin_{}{suffix}.wasm",
        family.replace('-', "_")
    ))
}

fn load(family: &str, draft: bool) -> Program {
    let path = component(family, draft);
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Sandbox::new(crate::hostile::relaxed())
        .unwrap()
        .load(&bytes)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every registry task, counts 3 and 4 of the counting tasks, and three-object transfers.
fn configurations() -> Vec<Task> {
    let mut tasks = registry();
    let three = [Item::ChocolatePudding, Item::Butter, Item::CreamCheese];
    for task in registry() {
        match task.kind {
            TaskKind::Pour { .. } | TaskKind::PressCount { .. } => {
                tasks.extend([task.with_count(3), task.with_count(4)]);
            }
            TaskKind::Transfer { .. } if task.id.starts_with("transfer-pudding-butter") => {
                tasks.push(task.with_objects(&three));
            }
            TaskKind::Transfer { .. } if task.id.starts_with("sequence-butter") => {
                tasks.push(task.with_objects(&three));
            }
            _ => {}
        }
    }
    tasks
}

/// A binding rendered the way the arena writes `hidden` values.
fn rendered(value: &Value) -> String {
    match value {
        Value::Text(t) => t.clone(),
        Value::Number(n) => format!("{n}"),
        Value::Point(p) => format!("{:.3},{:.3}", p.x, p.y),
    }
}

fn binding<'a>(memory: &'a Memory, name: &str) -> Option<&'a Value> {
    memory
        .bindings
        .iter()
        .find(|b| b.name == name)
        .map(|b| &b.value)
}

/// Where the program binds each kind of hidden state: the same name, except that observe-pick
/// binds the card's text as `cue` and the block it designates (the arena's `cue`) as `target`.
fn binding_for(task: &Task, key: &str) -> &'static str {
    match (&task.kind, key) {
        (TaskKind::ObservePick, "cue") => "target",
        (_, "objects") => "objects",
        (_, "pours") => "pours",
        (_, "origin") => "origin",
        _ => "cue",
    }
}

fn assert_init(task: &Task, seed: u64, program: &mut Program, label: &str) -> Memory {
    let arena = Arena::new(task, seed);
    let obs = convert::observation(&arena.program_observation());
    let memory = program
        .init(&task.instruction, &obs)
        .unwrap_or_else(|e| panic!("{label} {} seed {seed}: init: {e}", task.id));
    let plan: Vec<&str> = memory.plan.iter().map(|s| s.name.as_str()).collect();
    let stages: Vec<&str> = arena.stages().iter().map(|s| s.name.as_str()).collect();
    assert_eq!(plan, stages, "{label} {} seed {seed}", task.id);
    for (key, value) in &arena.ground_truth().hidden {
        let name = binding_for(task, key);
        let bound = binding(&memory, name).map(rendered);
        assert_eq!(
            bound.as_deref(),
            Some(value.as_str()),
            "{label} {} seed {seed}: hidden {key:?} should be bound as {name:?}: {:?}",
            task.id,
            memory.bindings
        );
    }
    // Hidden objects: their positions are remembered where perception last saw them.
    if let TaskKind::Transfer { objects, .. } = &task.kind {
        let truth = arena.ground_truth();
        for o in objects {
            let item = truth.items.iter().find(|i| i.name == o.name()).unwrap();
            let seen = binding(&memory, &format!("seen {}", o.name()));
            let Some(Value::Point(p)) = seen else {
                panic!(
                    "{label} {}: no seen {}: {:?}",
                    task.id,
                    o.name(),
                    memory.bindings
                )
            };
            assert!(!item.visible, "{} starts hidden", o.name());
            let [x, y, z] = item.position_m;
            assert!((p.x - x).abs() + (p.y - y).abs() + (p.z - z).abs() < 1e-9);
        }
    }
    program.select(&memory, &obs, &task.instruction).unwrap();
    memory
}

#[test]
fn every_program_plans_the_arenas_stages_and_binds_what_must_be_remembered() {
    let tasks = configurations();
    for draft in [false, true] {
        let label = if draft { "draft" } else { "program" };
        let mut programs: BTreeMap<&str, Program> = BTreeMap::new();
        for task in &tasks {
            let program = programs
                .entry(family(task))
                .or_insert_with(|| load(family(task), draft));
            for seed in 0..u64::from(task.episodes.min(10)) {
                assert_init(task, seed, program, label);
            }
        }
        assert_eq!(programs.len(), 5);
    }
}

#[test]
fn programs_refuse_instructions_of_other_families() {
    let task = Task::by_id("transfer-butter-cheese-plate").unwrap();
    let obs = convert::observation(&Arena::new(&task, 0).program_observation());
    for family in ["counting", "microwave", "observe-pick", "put-back"] {
        let mut program = load(family, false);
        assert!(
            program.init(&task.instruction, &obs).is_err(),
            "{family} accepted {:?}",
            task.instruction
        );
    }
}

/// The point a constraint reaches for, if it has a reach term at a point.
fn reach_point(c: &Constraint) -> Option<Vec3> {
    c.terms.iter().find_map(|t| match &t.kind {
        TermKind::Reach(Target::Point(p)) => Some(*p),
        _ => None,
    })
}

fn item_xy(arena: &Arena, name: &str) -> Option<[f64; 2]> {
    let truth = arena.ground_truth();
    let item = truth.items.iter().find(|i| i.name == name)?;
    Some([item.position_m[0], item.position_m[1]])
}

/// Where the expert goes during the arena's stage `name`, in the table plane; `None` where a
/// program may leave the policy unsteered (opening and closing a door).
fn expert_goes_for(arena: &Arena, name: &str) -> Option<[f64; 2]> {
    let words: Vec<&str> = name.split(' ').collect();
    if let Some(rest) = name.strip_prefix("pick ") {
        return item_xy(arena, rest.trim_end_matches(" again"));
    }
    if let Some(rest) = name.strip_prefix("lift ") {
        return item_xy(arena, rest);
    }
    if name.starts_with("place ") && name.ends_with(" was") {
        let origin = arena.ground_truth().hidden.get("origin")?.clone();
        let (x, y) = origin.split_once(',')?;
        return Some([x.parse().ok()?, y.parse().ok()?]);
    }
    if let Some((_, container)) = name
        .strip_prefix("place ")
        .and_then(|r| r.split_once(" in "))
    {
        return item_xy(arena, container);
    }
    if let Some((_, pad)) = name.split_once(" back on ") {
        return item_xy(arena, pad);
    }
    match words.first() {
        Some(&"pour") => match &arena.task().kind {
            TaskKind::Pour { target, .. } => item_xy(arena, target.name()),
            _ => None,
        },
        Some(&"press") => item_xy(arena, "button"),
        _ => None,
    }
}

/// A control step where the program steered somewhere other than where the expert went.
#[derive(Debug)]
#[allow(dead_code)] // read through Debug in failure messages
struct Miss {
    control_step: u32,
    stage: String,
    target: Option<[f64; 3]>,
    expected: [f64; 2],
}

/// One episode's record of how the program followed the arena.
#[derive(Debug, Default)]
struct Tracking {
    /// Per stage: control step at which the arena completed it, and at which the program did.
    arena_done: Vec<Option<u32>>,
    program_done: Vec<Option<u32>>,
    /// (control step, program stage, arena stage) where the program was ahead of the arena.
    ahead: Vec<(u32, u32, usize)>,
    /// Where the reach target missed the expert's goal.
    off_target: Vec<Miss>,
    steered_steps: u32,
    goal: bool,
    finished: bool,
}

/// Drive `task` with the expert, calling the program as the host loop does.
fn track(task: &Task, seed: u64, program: &mut Program) -> Tracking {
    let mut arena = Arena::new(task, seed);
    let mut expert = Expert::new(&arena);
    let mut vlm = SimulatedVlm::new(VlmErrorModel::default(), seed ^ 0x5eed);
    let mut pace = Pace::new(PaceConfig::default());
    let mut obs = convert::observation(&arena.program_observation());
    let mut memory = program.init(&task.instruction, &obs).unwrap();
    let stages = arena.stages().len();
    let mut t = Tracking {
        arena_done: vec![None; stages],
        program_done: vec![None; stages],
        ..Tracking::default()
    };
    let mut settle = 0;
    let mut step = 0u32;
    while !arena.is_done() && settle < 40 {
        let constraint = program.select(&memory, &obs, &task.instruction).unwrap();
        // The expert goes for its active stage's target; check the program steers there when
        // both are at the same stage.
        let arena_stage = arena.stage_progress().iter().filter(|d| **d).count();
        if arena_stage == memory.active as usize
            && let Some(stage) = arena.active_stage()
            && let Some(expected) = expert_goes_for(&arena, &stage.name)
        {
            let target = reach_point(&constraint);
            let hit = target.is_some_and(|p| {
                ((p.x - expected[0]).powi(2) + (p.y - expected[1]).powi(2)).sqrt() <= TARGET_XY_M
            });
            if hit {
                t.steered_steps += 1;
            } else {
                t.off_target.push(Miss {
                    control_step: step,
                    stage: stage.name.clone(),
                    target: target.map(|p| [p.x, p.y, p.z]),
                    expected,
                });
            }
        }
        // Execute one control step of the expert.
        let mut proprio = Vec::new();
        let mut values = Vec::new();
        for _ in 0..EXECUTE {
            let a = expert.act(&arena);
            arena.step(&a);
            values.extend(a.iter().map(|v| *v as f32));
            proprio.push(convert::proprio(&arena.program_observation().proprio));
        }
        obs = convert::observation(&arena.program_observation());
        for (k, done) in arena.stage_progress().iter().enumerate() {
            if *done && t.arena_done[k].is_none() {
                t.arena_done[k] = Some(step);
            }
        }
        // PACE: VLM answers that arrived, a new question when due, verify, vote, update.
        let stage = memory.plan.get(memory.active as usize).cloned();
        let mut event = false;
        if let Some(stage) = stage {
            let verdict = vlm
                .poll(step)
                .into_iter()
                .rev()
                .find(|a| {
                    a.stage == memory.active && Some(&a.question) == stage.verify.question.as_ref()
                })
                .and_then(|a| {
                    a.done.map(|done| VlmVerdict {
                        question: a.question.clone(),
                        done,
                        confidence: 1.0,
                    })
                });
            if let Some(question) = &stage.verify.question
                && step.is_multiple_of(VLM_EVERY)
            {
                let truth = arena
                    .stages()
                    .iter()
                    .zip(arena.stage_progress())
                    .find(|(s, _)| s.name == stage.name)
                    .map(|(_, done)| done);
                vlm.ask(VlmQuery {
                    step,
                    stage: memory.active,
                    question: question.clone(),
                    frames: Vec::new(),
                    truth,
                });
            }
            let evidence = Evidence {
                step: arena.step_index(),
                proprio,
                chunks: vec![Chunk {
                    horizon: EXECUTE as u32,
                    dim: 6,
                    values,
                }],
                keypoints: obs.keypoints.clone(),
                vlm: verdict,
            };
            let judgment = program.verify(&memory, &evidence).unwrap();
            let decision = pace.judge(
                memory.active,
                stage.verify.k,
                stage.verify.w,
                PaceEvidence {
                    program_done: judgment.done,
                    proprio: judgment.proprio,
                    vlm: evidence.vlm.as_ref().map(|v| v.done),
                },
            );
            event = decision.event;
        }
        let before = memory.active;
        memory = program.update(&memory, event, &obs).unwrap();
        for k in before..memory.active {
            if let Some(slot) = t.program_done.get_mut(k as usize) {
                *slot = Some(step);
            }
        }
        let arena_completed = arena.stage_progress().iter().filter(|d| **d).count();
        if memory.active as usize > arena_completed {
            t.ahead.push((step, memory.active, arena_completed));
        }
        step += 1;
        if memory.active as usize >= memory.plan.len() {
            // The host loop ends an episode when the plan is done.
            t.finished = true;
            break;
        }
        if expert.is_finished() {
            settle += 1;
        }
    }
    t.goal = arena.goal_reached();
    t
}

#[test]
fn programs_follow_the_expert_stage_by_stage_and_steer_where_it_goes() {
    let mut report = Vec::new();
    let mut failures = Vec::new();
    let mut programs: BTreeMap<&str, Program> = BTreeMap::new();
    for task in configurations() {
        let program = programs
            .entry(family(&task))
            .or_insert_with(|| load(family(&task), false));
        for seed in 0..3 {
            let t = track(&task, seed, program);
            let lags: Vec<i64> = t
                .arena_done
                .iter()
                .zip(&t.program_done)
                .map(|(a, p)| match (a, p) {
                    (Some(a), Some(p)) => i64::from(*p) - i64::from(*a),
                    _ => i64::MAX,
                })
                .collect();
            let worst = lags.iter().copied().max().unwrap_or(0);
            report.push(format!(
                "{} seed {seed}: finished {} goal {} lags {lags:?} steered {} off {}",
                task.id,
                t.finished,
                t.goal,
                t.steered_steps,
                t.off_target.len()
            ));
            let mut why = Vec::new();
            if !t.finished {
                why.push("the program never completed its plan".to_string());
            }
            if !t.goal {
                why.push("the arena's goal was not reached".to_string());
            }
            if !t.ahead.is_empty() {
                why.push(format!("ahead of the arena at {:?}", t.ahead));
            }
            if worst > i64::from(MAX_LAG) {
                why.push(format!("lags {lags:?} beyond {MAX_LAG}"));
            }
            if !t.off_target.is_empty() {
                why.push(format!("off target {:?}", t.off_target));
            }
            if t.steered_steps == 0 {
                why.push("never steered toward the expert's goal".to_string());
            }
            if !why.is_empty() {
                failures.push(format!("{} seed {seed}: {}", task.id, why.join("; ")));
            }
        }
    }
    println!("{}", report.join("\n"));
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
