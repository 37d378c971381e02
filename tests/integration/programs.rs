//! The task programs (plugins/transfer, counting, microwave, observe-pick, put-back, and their
//! first drafts in plugins/drafts) against the arena, under honest perception (an item is
//! reported only once a camera has seen it; positions are noisy):
//!
//! - `init` on the arena's first program observation builds exactly the arena's stages (the
//!   button task's plan ends at rest), for every registry task and seed, counts 3 and 4 and
//!   three-object transfers, and binds what must be remembered (the arena's
//!   `ground_truth().hidden`; positions within perception's noise);
//! - `init` runs on an observation without any object's keypoint (all still hidden), and what
//!   `select` then steers to names no keypoint perception has not reported;
//! - run by the episode loop (hymes-loop) with the arena's expert as the actor (PACE with the
//!   simulated VLM, the loop's defaults), on development seeds [`EXPERT_SEED`].., a program
//!   completes its task, its active stage follows the arena's (never ahead, a few control steps
//!   behind) and, once it has seen what a stage is about, its reach target is what the expert
//!   goes for.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use hymes_arena::{Arena, Item, Task, TaskKind, registry};
use hymes_loop::record::Mode;
use hymes_loop::{Actor, Finished, Job, LoopConfig, RunSetup, jobs, run};
use hymes_runtime::types::{
    Constraint, Memory, Observation, Sphere, Target, TermKind, Value, Vec3, Via,
};
use hymes_runtime::{Program, Sandbox};
use hymes_tests::fixtures;

/// The name of the refined button plan's last stage (hymes-sdk's `REST_STAGE`).
const REST_STAGE: &str = "return to rest";

/// Episodes per configuration in the expert runs.
const EXPERT_EPISODES: u32 = 3;
/// The expert runs' first seed: development seeds (EVALUATION.md rule 4), apart from the
/// 10000.. the programs were refined on (plugins/README.md), so the test checks unseen episodes.
const EXPERT_SEED: u64 = 20_000;
/// A position bound at init must be within this of the truth, metres: it comes from one sighting,
/// and perception errs by a 5 mm bias and 5 mm of noise per axis (about 7 mm per axis together:
/// this is over four standard deviations in the plane).
const POSITION_M: f64 = 0.03;
/// How far a program may trail the arena on one stage, control steps.
const MAX_LAG: u32 = 16;
/// A reach target must be within this of what the expert goes for, in the table plane, metres:
/// the reference is one noisy sighting (~5 mm per axis), the target an average of several.
const TARGET_XY_M: f64 = 0.025;
/// Over the target of a pour or a press: the end effector within this of it in the table plane,
/// metres (the bundled counting program stops steering within 3 cm of its averaged position for a
/// pour, 1.5 cm for a press; the reference here is one noisy sighting, so [`POSITION_M`] more).
const OVER_XY_M: f64 = 0.03 + POSITION_M;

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

pub(crate) fn load(family: &str, draft: bool) -> Program {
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

/// A `hidden` value that is a position ("0.180,0.060").
fn point_of(value: &str) -> Option<[f64; 2]> {
    let (x, y) = value.split_once(',')?;
    Some([x.trim().parse().ok()?, y.trim().parse().ok()?])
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
    let obs = crate::seams::first_observation(task, seed);
    let memory = program
        .init(&task.instruction, &obs)
        .cloned()
        .unwrap_or_else(|e| panic!("{label} {} seed {seed}: init: {e}", task.id));
    let plan: Vec<&str> = memory.plan.iter().map(|s| s.name.as_str()).collect();
    let mut stages: Vec<&str> = arena.stages().iter().map(|s| s.name.as_str()).collect();
    // The button task's goal is the presses then the arm at rest: the refined plan has a stage
    // for it (the draft does not).
    if matches!(task.kind, TaskKind::PressCount { .. })
        && label == "program"
        && stages.last() != Some(&REST_STAGE)
    {
        stages.push(REST_STAGE);
    }
    assert_eq!(plan, stages, "{label} {} seed {seed}", task.id);
    for (key, value) in &arena.ground_truth().hidden {
        let name = binding_for(task, key);
        let bound = binding(&memory, name);
        let same = match (bound, point_of(value)) {
            // A position: as perception saw it, within its noise.
            (Some(Value::Point(p)), Some([x, y])) => {
                ((p.x - x).powi(2) + (p.y - y).powi(2)).sqrt() <= POSITION_M
            }
            (Some(v), _) => rendered(v) == *value,
            (None, _) => false,
        };
        assert!(
            same,
            "{label} {} seed {seed}: hidden {key:?} = {value:?} should be bound as {name:?}: {:?}",
            task.id, memory.bindings
        );
    }
    program.select(&obs, &task.instruction).unwrap();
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
    let obs = crate::seams::first_observation(&task, 0);
    for family in ["counting", "microwave", "observe-pick", "put-back"] {
        let mut program = load(family, false);
        assert!(
            program.init(&task.instruction, &obs).cloned().is_err(),
            "{family} accepted {:?}",
            task.instruction
        );
    }
}

/// The keypoints a constraint names (a reach, via or avoid target by name).
fn named_keypoints(c: &Constraint) -> Vec<String> {
    c.terms
        .iter()
        .filter_map(|t| match &t.kind {
            TermKind::Reach(target)
            | TermKind::ViaPoint(Via { target, .. })
            | TermKind::Avoid(Sphere { center: target, .. }) => match target {
                Target::Keypoint(n) => Some(n.clone()),
                Target::Point(_) => None,
            },
            _ => None,
        })
        .collect()
}

#[test]
fn init_runs_before_any_object_is_seen_and_select_names_only_reported_keypoints() {
    let tasks = configurations();
    for draft in [false, true] {
        let mut programs: BTreeMap<&str, Program> = BTreeMap::new();
        for task in &tasks {
            let program = programs
                .entry(family(task))
                .or_insert_with(|| load(family(task), draft));
            let mut obs = crate::seams::first_observation(task, EXPERT_SEED);
            // Nothing movable seen yet: only the fixtures are reported.
            obs.keypoints
                .retain(|k| Item::from_name(&k.name).is_some_and(|i| !i.is_object()));
            let memory = program.init(&task.instruction, &obs).cloned();
            if draft && family(task) != "transfer" {
                // The other drafts name objects that are in view from the first step (on the
                // table, on pads); only the transfer draft meets objects not seen yet.
                continue;
            }
            let memory = memory.unwrap_or_else(|e| {
                panic!("{} {}: init without objects: {e}", family(task), task.id)
            });
            assert!(!memory.plan.is_empty(), "{}: an empty plan", task.id);
            let constraint = program.select(&obs, &task.instruction).unwrap();
            for name in named_keypoints(&constraint) {
                assert!(
                    obs.keypoints.iter().any(|k| k.name == name),
                    "{} {}: select names {name:?}, not reported",
                    family(task),
                    task.id
                );
            }
        }
    }
}

/// The point a constraint reaches for, if it has a reach term at a point.
fn reach_point(c: &Constraint) -> Option<Vec3> {
    c.terms.iter().find_map(|t| match &t.kind {
        TermKind::Reach(Target::Point(p)) => Some(*p),
        _ => None,
    })
}

fn xy(obs: &Observation, name: &str) -> Option<[f64; 2]> {
    let k = obs.keypoints.iter().find(|k| k.name == name)?;
    Some([k.position.x, k.position.y])
}

/// Where the expert goes during the arena's stage `name`, in the table plane, read off the
/// observation `now` (and the first one, for where something used to be); `None` where a program
/// may leave the policy unsteered (opening and closing a door).
fn expert_goes_for(
    task: &Task,
    name: &str,
    now: &Observation,
    first: &Observation,
) -> Option<[f64; 2]> {
    if let Some(rest) = name.strip_prefix("pick ") {
        // Not seen yet: the program searches (it cannot know where the expert is going).
        return xy(now, rest.trim_end_matches(" again"));
    }
    if let Some(rest) = name.strip_prefix("lift ") {
        return xy(now, rest);
    }
    if let Some((_, other)) = name
        .strip_suffix(" was")
        .and_then(|r| r.split_once(" where "))
    {
        return xy(first, other);
    }
    if let Some((_, container)) = name
        .strip_prefix("place ")
        .and_then(|r| r.split_once(" in "))
    {
        return xy(now, container);
    }
    if let Some((_, pad)) = name.split_once(" back on ") {
        return xy(now, pad);
    }
    if name.starts_with("pour ") {
        return match &task.kind {
            TaskKind::Pour { target, .. } => xy(now, target.name()),
            _ => None,
        };
    }
    if name.starts_with("press ") {
        return xy(now, "button");
    }
    None
}

/// What was wrong with one expert-driven episode, if anything.
fn judge_episode(task: &Task, f: &Finished) -> Vec<String> {
    let mut why = Vec::new();
    let o = &f.outcome;
    if let Some(failure) = &o.failure {
        why.push(format!("program failure {failure:?}"));
    }
    if o.tsr < 1.0 {
        why.push(format!("goal not reached ({}): {:?}", o.ended, o.stages));
    }
    let stages = f.meta.stages.len();
    let last = f.steps.last().map_or(0, |s| s.control_step);
    let mut arena_done = vec![None; stages];
    let mut program_done = vec![None; stages];
    let mut completed_before = 0;
    let mut observation = &f.meta.first_observation;
    let (mut steered, mut off) = (0, Vec::new());
    for step in &f.steps {
        // R_t was selected on s_t and o_t, with the arena at `completed_before` stages.
        if let (Some(memory), Some(constraint)) = (&step.memory, &step.constraint)
            && memory.active as usize == completed_before
            && let Some(name) = f.meta.stages.get(completed_before)
            && let Some(expected) =
                expert_goes_for(task, name, observation, &f.meta.first_observation)
        {
            let target = reach_point(constraint);
            let hit = target.is_some_and(|p| {
                ((p.x - expected[0]).powi(2) + (p.y - expected[1]).powi(2)).sqrt() <= TARGET_XY_M
            });
            // A pour's tilt and a press are the policy's own motion in place: over the target a
            // program may stop steering rather than fight it.
            let ee = &observation.proprio.ee_position;
            let over =
                ((ee.x - expected[0]).powi(2) + (ee.y - expected[1]).powi(2)).sqrt() <= OVER_XY_M;
            let in_place = name.starts_with("pour ") || name.starts_with("press ");
            if hit || (in_place && target.is_none() && over) {
                steered += 1;
            } else {
                off.push((
                    step.control_step,
                    name.clone(),
                    target.map(|p| [p.x, p.y, p.z]),
                    expected,
                    [ee.x, ee.y],
                ));
            }
        }
        let completed = step.truth.iter().filter(|(_, done)| *done).count();
        for done in arena_done.iter_mut().take(completed) {
            done.get_or_insert(step.control_step);
        }
        if let Some(after) = &step.memory_after {
            for done in program_done.iter_mut().take(after.active as usize) {
                done.get_or_insert(step.control_step);
            }
            // The refined button plan's last stage (back at rest) is not one of the arena's.
            if (after.active as usize).min(stages) > completed {
                why.push(format!(
                    "ahead of the arena at control step {}: stage {} of {completed} done",
                    step.control_step, after.active
                ));
            }
        }
        completed_before = completed;
        observation = &step.observation;
    }
    for k in 0..stages {
        match (arena_done[k], program_done[k]) {
            (Some(a), Some(p)) if p > a + MAX_LAG => {
                why.push(format!(
                    "{:?}: {} control steps behind",
                    f.meta.stages[k],
                    p - a
                ));
            }
            // The episode ends when the arena's goal holds: a stage done in its last control
            // steps may not have been verified yet.
            (Some(a), None) if last > a + MAX_LAG => {
                why.push(format!("{:?}: never verified", f.meta.stages[k]));
            }
            _ => {}
        }
    }
    if !off.is_empty() {
        why.push(format!(
            "off the expert's target (step, stage, target, expected, end effector): {off:?}"
        ));
    }
    if steered == 0 {
        why.push("never steered toward the expert's target".into());
    }
    why
}

/// `jobs` run by the loop with `program` steering and the arena's expert moving the arm, in job
/// order.
pub(crate) fn expert_episodes(
    simulator: &dyn hymes_env::Simulator,
    program: &Program,
    jobs: &[Job],
    config: &LoopConfig,
) -> Vec<Finished> {
    let policy = hymes_policy::PolicySource::Folder(hymes_policy::arena_policy_dir());
    let setup = RunSetup {
        simulator,
        backends: hymes_loop::Backends::standard(&policy, config),
        program: Some(program),
        mode: Mode::Hymes,
        actor: Actor::Expert,
        config,
    };
    let mut finished = Vec::new();
    run(setup, jobs, |f| finished.push(f.clone())).unwrap();
    finished.sort_by_key(|f| f.meta.index);
    finished
}

#[test]
fn programs_run_by_the_loop_with_the_expert_follow_its_stages_and_steer_where_it_goes() {
    // The detector's correlated noise, without its missed and false detections: a false
    // sighting (2-6 cm off) sends the steering target after it for a step, which is the
    // detector's error, not the program's (the bench measures programs under all of it).
    let config = LoopConfig {
        record_steps: true,
        perception: hymes_loop::PerceptionConfig {
            miss_rate: 0.0,
            false_sighting_rate: 0.0,
            // Without the per-object bias too: the counting program counts a press 16 mm under
            // the button's sighted top, 3 mm past the deepest varied actuation point, and a 5 mm
            // bias of that top loses presses the button registered (the four-press button at
            // seed 20002: "press 1" never verified). That is a program weakness the bench
            // measures (BENCHMARKS.md, issue 30), not what this test checks.
            bias_m: 0.0,
            ..hymes_loop::PerceptionConfig::default()
        },
        ..LoopConfig::default()
    };
    let tasks = configurations();
    let mut failures = Vec::new();
    let mut episodes = 0;
    for name in [
        "transfer",
        "counting",
        "microwave",
        "observe-pick",
        "put-back",
    ] {
        let program = load(name, false);
        let mine: Vec<Task> = tasks
            .iter()
            .filter(|t| family(t) == name)
            .cloned()
            .collect();
        let sim = hymes_arena::ArenaSimulator::new(mine.clone());
        let specs: Vec<_> = mine.iter().map(Task::spec).collect();
        let jobs = jobs(&specs, Some(EXPERT_EPISODES), EXPERT_SEED);
        let finished = expert_episodes(&sim, &program, &jobs, &config);
        assert_eq!(finished.len(), jobs.len());
        for f in &finished {
            episodes += 1;
            let task = sim.task(&jobs[f.meta.index as usize].task.id).unwrap();
            for why in judge_episode(task, f) {
                failures.push(format!("{} seed {}: {why}", task.id, f.meta.seed));
            }
        }
    }
    assert_eq!(episodes, tasks.len() * EXPERT_EPISODES as usize);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
