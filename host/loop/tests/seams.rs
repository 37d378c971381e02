//! The loop runs any world behind the seams, not only the arena: a toy simulator (a cup that
//! comes into view at step 6, a goal the scorer alone decides) driven end to end; and the oracle
//! judge moves a program on exactly when the toy's scorer says; and a VLM answer reaches the
//! program with the step it was asked at, only while the stage it was asked about lasts, even when
//! it arrives between two completion queries.

use std::cell::RefCell;
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use hymes_loop::record::Mode;
use hymes_loop::{
    ActionSpace, Actor, Arm, CameraView, EnvError, Environment, Finished, LoopConfig, PaceConfig,
    RunSetup, Scorer, Simulator, SimulatorEpisode, StageJudge, TaskSpec, TraceReader, TraceWriter,
    VlmBackend, VlmErrorModel, VlmTruth, finished_bound, jobs, run,
};
use hymes_runtime::{Limits, Program, Sandbox};

/// A still arm; a cup in view from step `CUP_AT`; the goal holds once the arm has held still for
/// `GOAL_AT` steps.
const CUP_AT: u32 = 6;
const GOAL_AT: u32 = 21;

/// Task `toy-stages`: stage `first` is complete from step `FIRST_AT` but its check holds only
/// through step `FIRST_AT + 1`, then again from `FIRST_BACK`; `second` holds from `SECOND_AT`; the
/// goal from `STAGES_GOAL_AT`.
const FIRST_AT: u32 = 6;
const FIRST_BACK: u32 = 12;
const SECOND_AT: u32 = 16;
const STAGES_GOAL_AT: u32 = 40;

#[derive(Debug, Default)]
struct Toy {
    step: u32,
    joints: [f64; 6],
    /// The `toy-stages` task.
    stages: bool,
    /// The `toy-vlm` task: a camera can see that the stage is done from step `VLM_DONE_AT`.
    vlm: bool,
    /// A slow episode: its first step waits until this many episodes have reached the caller (or
    /// 60 s went by).
    gate: Option<(Arc<AtomicUsize>, usize)>,
    /// The `toy-fault` task: the environment faults (a real arm's bus) from this step on.
    fault_at: Option<u32>,
    /// The `toy-glimpse` task: the cup is in view only from `GLIMPSE_FROM` to before
    /// `GLIMPSE_TO`.
    glimpse: bool,
}

/// `toy-glimpse`: the cup in view over these steps only.
const GLIMPSE_FROM: u32 = 8;
const GLIMPSE_TO: u32 = 24;
/// `toy-glimpse`'s goal: well after the cup has gone.
const GLIMPSE_GOAL_AT: u32 = 60;

/// `toy-vlm`: the VLM sees "done" from this step on; the goal holds from `VLM_GOAL_AT`.
const VLM_DONE_AT: u32 = 30;
const VLM_GOAL_AT: u32 = 160;

struct ToyEnv(Rc<RefCell<Toy>>);
struct ToyScorer(Rc<RefCell<Toy>>);

impl Environment for ToyEnv {
    fn action_space(&self) -> ActionSpace {
        ActionSpace::So101JointPositions
    }
    fn step_index(&self) -> u32 {
        self.0.borrow().step
    }
    fn time_s(&self) -> f64 {
        f64::from(self.0.borrow().step) / 30.0
    }
    fn step_limit_reached(&self) -> bool {
        self.0.borrow().step >= 200 || self.fault().is_some()
    }
    fn fault(&self) -> Option<String> {
        let t = self.0.borrow();
        t.fault_at
            .filter(|at| t.step >= *at)
            .map(|at| format!("bus fault at step {at}: no answer"))
    }
    fn proprio(&self) -> hymes_env::Proprio {
        let t = self.0.borrow();
        hymes_env::Proprio {
            joints_rad: t.joints[..5].to_vec(),
            ee_position_m: [0.2, 0.0, 0.1],
            gripper: 1.0,
        }
    }
    fn hold(&self) -> Vec<f64> {
        self.0.borrow().joints.to_vec()
    }
    fn policy_input(&self) -> Vec<f32> {
        vec![0.0; 128]
    }
    fn camera(&self) -> CameraView {
        let (step, glimpse) = {
            let t = self.0.borrow();
            (t.step, t.glimpse)
        };
        let in_view = if glimpse {
            (GLIMPSE_FROM..GLIMPSE_TO).contains(&step)
        } else {
            step >= CUP_AT
        };
        CameraView {
            in_view: in_view
                .then(|| hymes_env::Sighting::new("cup", [0.25, 0.05, 0.03]))
                .into_iter()
                .collect(),
            text: None,
        }
    }
    fn frame_png(&self) -> Option<Vec<u8>> {
        None
    }
    fn execute(&mut self, row: &[f64]) {
        let mut t = self.0.borrow_mut();
        if let Some((delivered, n)) = t.gate.take() {
            let until = Instant::now() + Duration::from_secs(60);
            while delivered.load(Ordering::SeqCst) < n && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        t.joints.copy_from_slice(&row[..6]);
        t.step += 1;
    }
}

impl Scorer for ToyScorer {
    fn stages(&self) -> Vec<(String, bool)> {
        let t = self.0.borrow();
        if t.stages {
            return vec![
                ("first".into(), t.step >= FIRST_AT),
                ("second".into(), t.step >= SECOND_AT),
            ];
        }
        vec![("wait".into(), t.step >= GOAL_AT)]
    }
    fn stages_now(&self) -> Vec<bool> {
        let t = self.0.borrow();
        if t.stages {
            let first = (FIRST_AT..=FIRST_AT + 1).contains(&t.step) || t.step >= FIRST_BACK;
            return vec![first, t.step >= SECOND_AT];
        }
        vec![t.step >= GOAL_AT]
    }
    fn csr(&self) -> f64 {
        let done = self.stages();
        done.iter().filter(|(_, d)| *d).count() as f64 / done.len() as f64
    }
    fn goal_reached(&self) -> bool {
        let t = self.0.borrow();
        let at = match (t.stages, t.vlm, t.glimpse) {
            (true, ..) => STAGES_GOAL_AT,
            (_, true, _) => VLM_GOAL_AT,
            (.., true) => GLIMPSE_GOAL_AT,
            _ => GOAL_AT,
        };
        t.step >= at
    }
    fn vlm_truth(&self, _stage: &str) -> VlmTruth {
        let t = self.0.borrow();
        if t.vlm {
            VlmTruth::Visible {
                done: t.step >= VLM_DONE_AT,
            }
        } else {
            VlmTruth::Unknown
        }
    }
    fn expert(&mut self, rows: usize) -> Option<Vec<f64>> {
        let hold = self.0.borrow().joints;
        Some(hold.iter().copied().cycle().take(rows * 6).collect())
    }
}

struct ToySimulator;

impl Simulator for ToySimulator {
    fn episode(&self, task: &TaskSpec, _seed: u64) -> Result<SimulatorEpisode, EnvError> {
        if !["toy", "toy-stages", "toy-vlm", "toy-fault", "toy-glimpse"].contains(&task.id.as_str())
        {
            return Err(EnvError::UnknownTask(task.id.clone()));
        }
        let toy = Rc::new(RefCell::new(Toy {
            stages: task.id == "toy-stages",
            vlm: task.id == "toy-vlm",
            fault_at: (task.id == "toy-fault").then_some(8),
            glimpse: task.id == "toy-glimpse",
            ..Toy::default()
        }));
        Ok(SimulatorEpisode {
            environment: Box::new(ToyEnv(toy.clone())),
            scorer: Box::new(ToyScorer(toy)),
        })
    }
}

/// The toy world whose episode of seed 0 is the slow one: it finishes only after `after` other
/// episodes have reached the caller.
struct SlowFirst {
    delivered: Arc<AtomicUsize>,
    after: usize,
}

impl Simulator for SlowFirst {
    fn episode(&self, _task: &TaskSpec, seed: u64) -> Result<SimulatorEpisode, EnvError> {
        let toy = Rc::new(RefCell::new(Toy {
            gate: (seed == 0).then(|| (self.delivered.clone(), self.after)),
            ..Toy::default()
        }));
        Ok(SimulatorEpisode {
            environment: Box::new(ToyEnv(toy.clone())),
            scorer: Box::new(ToyScorer(toy)),
        })
    }
}

fn toy(id: &str) -> TaskSpec {
    TaskSpec {
        id: id.into(),
        category: "toy".into(),
        instruction: "wait for the cup".into(),
        episodes: 2,
        step_limit: 200,
    }
}

/// The expert arm on `simulator` under `config`: the baseline when `program` is None, else
/// steered by it (the loop needs a policy folder even so: the arena's, for its manifest).
fn expert<'a>(
    simulator: &'a dyn Simulator,
    policy: &'a hymes_policy::PolicySource,
    program: Option<&'a Program>,
    config: &'a LoopConfig,
) -> RunSetup<'a> {
    RunSetup {
        simulator,
        backends: hymes_loop::Backends::standard(policy, config),
        program,
        mode: if program.is_some() {
            Mode::Hymes
        } else {
            Mode::Baseline
        },
        actor: Actor::Expert,
        config,
    }
}

#[test]
fn the_loop_runs_a_world_it_has_never_heard_of() {
    let config = LoopConfig {
        record_steps: true,
        ..LoopConfig::default()
    };
    let policy_dir = hymes_policy::PolicySource::Folder(hymes_policy::arena_policy_dir());
    let setup = expert(&ToySimulator, &policy_dir, None, &config);
    let mut finished = Vec::new();
    let outcomes = run(setup, &jobs(&[toy("toy")], None, 0), |f| {
        finished.push(f.clone())
    })
    .expect("runs");
    assert_eq!(outcomes.len(), 2);
    for o in &outcomes {
        // The scorer's goal predicate ends the episode at the first control step past it.
        assert_eq!(o.ended, "goal");
        assert_eq!((o.tsr, o.csr), (1.0, 1.0));
        assert_eq!(o.arena_steps, 24, "six control steps of four rows");
    }
    for f in &finished {
        assert_eq!(f.meta.stages, ["wait"]);
        assert!(f.meta.first_observation.keypoints.is_empty());
        for s in &f.steps {
            // perception reports the cup only once the camera has shown it
            assert_eq!(
                s.observation.keypoints.len(),
                usize::from(s.arena_step >= CUP_AT),
                "step {}",
                s.arena_step
            );
        }
    }
}

#[test]
fn an_environment_that_faults_ends_its_episode_as_a_robot_failure_naming_the_fault() {
    let config = LoopConfig::default();
    let policy_dir = hymes_policy::PolicySource::Folder(hymes_policy::arena_policy_dir());
    let setup = expert(&ToySimulator, &policy_dir, None, &config);
    let outcomes = run(setup, &jobs(&[toy("toy-fault")], Some(1), 0), |_| {}).expect("runs");
    let o = &outcomes[0];
    assert_eq!(o.ended, "failure");
    let failure = o.failure.as_ref().expect("a failure");
    assert_eq!(failure.kind, "robot");
    assert!(
        failure.message.contains("bus fault at step 8"),
        "{failure:?}"
    );
    assert_eq!(o.arena_steps, 8, "nothing executes after the fault");
}

#[test]
fn a_task_the_simulator_does_not_know_is_a_clear_error() {
    let config = LoopConfig::default();
    let policy_dir = hymes_policy::PolicySource::Folder(hymes_policy::arena_policy_dir());
    let setup = expert(&ToySimulator, &policy_dir, None, &config);
    let Err(err) = run(setup, &jobs(&[toy("nope")], Some(1), 0), |_| {}) else {
        panic!("an unknown task ran");
    };
    let text = err.to_string();
    assert!(
        text.contains("nope") && text.contains("unknown task"),
        "{text}"
    );
}

/// The stubborn fixture (its own verification never says done) run on `toy-stages` under `judge`.
fn stubborn_under(judge: StageJudge) -> Vec<Finished> {
    let config = LoopConfig {
        record_steps: true,
        judge,
        ..LoopConfig::default()
    };
    fixture_on_toy("stubborn", "toy-stages", &config)
}

/// One episode of the fixture `fixture` on the toy task `task`, steered, by the expert.
fn fixture_on_toy(fixture: &str, task: &str, config: &LoopConfig) -> Vec<Finished> {
    let bytes = hymes_tests::fixtures().bytes(fixture);
    let program: Program = Sandbox::new(Limits::default())
        .and_then(|s| s.load(&bytes))
        .unwrap_or_else(|e| panic!("the {fixture} fixture loads: {e}"));
    let policy_dir = hymes_policy::PolicySource::Folder(hymes_policy::arena_policy_dir());
    let setup = expert(&ToySimulator, &policy_dir, Some(&program), config);
    let mut finished = Vec::new();
    run(setup, &jobs(&[toy(task)], Some(1), 0), |f| {
        finished.push(f.clone())
    })
    .expect("runs");
    finished
}

/// The active stage after each control step's update.
fn active_after(f: &Finished) -> Vec<u32> {
    f.steps
        .iter()
        .map(|s| s.memory_after.as_ref().expect("a memory").active)
        .collect()
}

#[test]
fn under_pace_a_program_whose_verify_never_fires_stays_put() {
    let finished = stubborn_under(StageJudge::Pace);
    let f = &finished[0];
    assert_eq!(f.outcome.ended, "goal");
    assert!(
        f.outcome.transitions.is_empty(),
        "{:?}",
        f.outcome.transitions
    );
    assert!(active_after(f).iter().all(|a| *a == 0));
    assert!(f.steps.iter().all(|s| s.oracle.is_none()));
}

#[test]
fn under_the_oracle_the_same_program_follows_the_scorer() {
    let finished = stubborn_under(StageJudge::Oracle);
    let f = &finished[0];
    // Four rows a control step: control step c ends at arena step 4 (c + 1), and each stage's
    // vote is the SDK's 3 of 5, over one oracle judgment a control step. `first` is complete from
    // step 6 but its check no longer holds at step 8, so its judgments say done from step 12
    // (control steps 2, 3, 4: it fires at 4); `second` holds from step 16 and its fresh vote
    // fires after control steps 5, 6, 7; `idle` is no scorer stage: PACE keeps it.
    assert_eq!(
        f.outcome.transitions,
        [(4, "first".to_string()), (7, "second".to_string())]
    );
    assert_eq!(active_after(f)[..8], [0, 0, 0, 0, 1, 1, 1, 2]);
    assert!(active_after(f)[7..].iter().all(|a| *a == 2));
    assert_eq!(f.outcome.ended, "goal");
    let at = |c: usize| f.steps[c].oracle.clone().expect("judged by the oracle");
    assert!(
        !at(0).completed && !at(0).judgment,
        "nothing done at step 4"
    );
    assert!(at(1).completed && !at(1).holds && !at(1).judgment && !at(1).event);
    assert!(at(2).judgment && at(2).yes == 1 && !at(2).event);
    assert!(at(4).event && at(4).scorer_stage == 0);
    assert!(at(5).judgment && at(5).yes == 1 && at(5).scorer_stage == 1);
    assert!(at(7).event && at(7).scorer_stage == 1);
    assert!(
        f.steps[8..].iter().all(|s| s.oracle.is_none()),
        "idle is PACE's"
    );
    // Every step records the truth the oracle read.
    assert!(
        f.steps
            .iter()
            .all(|s| s.truth.len() == 2 && s.truth_now.len() == 2)
    );
}

/// The vlm-age fixture (two stages, each done when a VLM answer at most 20 steps old says so) on
/// `toy-vlm`, queried every 4 control steps, asking every 2, the VLM answering right after 3: every
/// answer arrives between two queries.
#[test]
fn a_vlm_answer_reaches_the_next_query_with_its_step_and_only_for_its_stage() {
    let config = LoopConfig {
        record_steps: true,
        pace: PaceConfig {
            query_every: 4,
            ..PaceConfig::default()
        },
        vlm_every: 2,
        vlm: VlmBackend::Simulated(VlmErrorModel {
            false_positive: 0.0,
            false_negative: 0.0,
            latency_steps: 3,
            ..VlmErrorModel::default()
        }),
        ..LoopConfig::default()
    };
    let finished = fixture_on_toy("vlm-age", "toy-vlm", &config);
    let f = &finished[0];
    assert_eq!(f.outcome.ended, "plan done", "{:?}", f.outcome);
    let queries: Vec<_> = f.steps.iter().filter_map(|s| s.query.as_ref()).collect();
    assert!(queries.len() >= 5, "{} queries", queries.len());
    let verdicts: Vec<_> = queries
        .iter()
        .filter_map(|q| q.evidence.vlm.as_ref().map(|v| (q.evidence.step, v)))
        .collect();
    assert!(
        verdicts.len() * 2 >= queries.len(),
        "answers arriving between queries wait for the next one: {} of {} queries had one",
        verdicts.len(),
        queries.len()
    );
    // Asked 3 control steps (12 environment steps) before it arrived, one step before the query.
    for (step, v) in &verdicts {
        assert_eq!(
            step - v.asked_at,
            16,
            "query at {step}, asked at {}",
            v.asked_at
        );
        assert_eq!(v.done, v.asked_at >= VLM_DONE_AT, "{v:?}");
    }
    // Both stages move on by the VLM's word, each on an answer asked while it was active.
    assert_eq!(
        f.outcome.transitions.len(),
        2,
        "{:?}",
        f.outcome.transitions
    );
    let second_began = f
        .steps
        .iter()
        .find(|s| s.memory.as_ref().is_some_and(|m| m.active == 1))
        .map(|s| s.arena_step)
        .expect("watch 2 becomes active");
    for s in &f.steps {
        if let (Some(m), Some(q)) = (&s.memory, &s.query)
            && m.active == 1
            && let Some(v) = &q.evidence.vlm
        {
            assert!(
                v.asked_at >= second_began,
                "watch 2 judged on an answer asked at {} during watch 1 (it began at {})",
                v.asked_at,
                second_began
            );
        }
    }
}

#[test]
fn a_slow_first_episode_holds_no_finished_episode_back_from_the_trace() {
    // `hymes run --record` writes each episode as it reaches the caller; before, the episodes
    // that finished behind a slow first one waited in memory until it was done.
    let episodes = 6;
    let delivered = Arc::new(AtomicUsize::new(0));
    let simulator = SlowFirst {
        delivered: delivered.clone(),
        after: episodes - 1,
    };
    let config = LoopConfig {
        record_steps: true,
        batch: 1,
        workers: 2,
        ..LoopConfig::default()
    };
    let policy_dir = hymes_policy::PolicySource::Folder(hymes_policy::arena_policy_dir());
    let setup = expert(&simulator, &policy_dir, None, &config);
    let dir = std::env::temp_dir().join(format!("hymes-seams-{}-slow", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let path = dir.join("run.mcap");
    let run_meta = hymes_loop::record::RunMeta {
        hymes_version: "test".into(),
        mode: Mode::Baseline,
        judge: StageJudge::Pace,
        policy: hymes_loop::record::Identity {
            name: "arena-policy".into(),
            digest: String::new(),
        },
        program: None,
        settings: config.settings(),
    };
    let mut writer = TraceWriter::create(&path, &run_meta).expect("create");
    let mut order = Vec::new();
    let mut held_most = 0;
    let mut handed = Vec::new();
    run(setup, &jobs(&[toy("toy")], Some(episodes as u32), 0), |f| {
        writer.episode(f).expect("written");
        order.push(f.meta.index);
        // Every episode the caller was handed is in the file: none waits for another.
        let written = writer.summary().episodes as usize;
        held_most = held_most.max(order.len() - written);
        handed.push(f.clone());
        delivered.fetch_add(1, Ordering::SeqCst);
    })
    .expect("runs");
    writer.finish().expect("finish");
    assert_eq!(order.len(), episodes);
    assert_eq!(
        order.last(),
        Some(&0),
        "episode 0 was the slow one: {order:?}"
    );
    assert_eq!(held_most, 0);
    assert!(finished_bound(config.workers) <= config.workers);
    // Read back in job order, as they were handed over.
    let trace = TraceReader::open(&path).expect("read");
    handed.sort_by_key(|f| f.meta.index);
    assert_eq!(trace.episodes.len(), episodes);
    for (read, f) in trace.episodes.iter().zip(&handed) {
        assert_eq!(read.meta, f.meta);
        assert_eq!(read.steps, f.steps);
        assert_eq!(read.outcome.as_ref(), Some(&f.outcome));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The big-plan fixture (a plan near the 256 KiB value bound, sent back whole by every update) on
/// `toy-stages` with `instruction` ("change": each update also bumps a counter).
fn big_plan_on_toy(instruction: &str) -> Finished {
    let bytes = hymes_tests::fixtures().bytes("big-plan");
    let program: Program = Sandbox::new(Limits::default())
        .and_then(|s| s.load(&bytes))
        .expect("the big-plan fixture loads");
    let config = LoopConfig {
        record_steps: true,
        ..LoopConfig::default()
    };
    let policy_dir = hymes_policy::PolicySource::Folder(hymes_policy::arena_policy_dir());
    let setup = expert(&ToySimulator, &policy_dir, Some(&program), &config);
    let task = TaskSpec {
        instruction: instruction.into(),
        ..toy("toy-stages")
    };
    let mut finished = Vec::new();
    run(setup, &jobs(&[task], Some(1), 0), |f| {
        finished.push(f.clone())
    })
    .expect("runs");
    finished.pop().expect("one episode")
}

/// How many distinct memories (by allocation) an episode's records hold, and how many
/// `/hymes/memory` messages its trace has.
fn memories_held_and_written(f: &Finished) -> (usize, usize) {
    let mut held: Vec<*const hymes_runtime::types::Memory> = Vec::new();
    let all = f.meta.initial_memory.iter().chain(
        f.steps
            .iter()
            .flat_map(|s| s.memory.iter().chain(s.memory_after.iter())),
    );
    for m in all {
        let p = Arc::as_ptr(m);
        if !held.contains(&p) {
            held.push(p);
        }
    }
    let dir = std::env::temp_dir().join(format!(
        "hymes-seams-{}-{}",
        std::process::id(),
        f.meta.instruction
    ));
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let path = dir.join("run.mcap");
    let run_meta = hymes_loop::record::RunMeta {
        hymes_version: "test".into(),
        mode: Mode::Hymes,
        judge: StageJudge::Pace,
        policy: hymes_loop::record::Identity {
            name: "arena-policy".into(),
            digest: String::new(),
        },
        program: None,
        settings: LoopConfig::default().settings(),
    };
    let mut writer = TraceWriter::create(&path, &run_meta).expect("create");
    writer.episode(f).expect("written");
    writer.finish().expect("finish");
    let bytes = std::fs::read(&path).expect("read");
    let written = mcap::MessageStream::new(&bytes)
        .expect("stream")
        .filter(|m| m.as_ref().expect("message").channel.topic == "/hymes/memory")
        .count();
    // The trace reads back as recorded.
    let trace = TraceReader::open(&path).expect("read");
    assert_eq!(trace.episodes[0].steps, f.steps);
    let _ = std::fs::remove_dir_all(&dir);
    (held.len(), written)
}

#[test]
fn an_unchanged_large_memory_is_held_and_written_once_per_episode() {
    let f = big_plan_on_toy("wait for the cup");
    assert!(f.steps.len() >= 5, "{} steps", f.steps.len());
    assert!(f.outcome.failure.is_none(), "{:?}", f.outcome.failure);
    let plan = &f.meta.initial_memory.as_ref().expect("s_1").plan;
    assert_eq!(plan.len(), 28, "the fixture's near-cap plan");
    // Before: two copies in every step's record, four in every step's trace messages.
    assert_eq!(memories_held_and_written(&f), (1, 1));
}

#[test]
fn a_memory_that_changes_every_step_is_held_and_written_once_per_change() {
    let f = big_plan_on_toy("change");
    let steps = f.steps.len();
    assert!(steps >= 5, "{steps} steps");
    // s_1, then one new memory per update.
    assert_eq!(memories_held_and_written(&f), (steps + 1, steps + 1));
}

/// Whether the cup is in view in a step's observation (what perception reported after it).
fn cup_in_view(step: &hymes_loop::record::StepRecord) -> bool {
    step.observation
        .keypoints
        .iter()
        .any(|k| k.name == "cup" && k.visible)
}

#[test]
fn the_hierarchical_arm_chooses_each_stage_from_that_steps_observation_alone() {
    let mut memory = LoopConfig {
        record_steps: true,
        ..LoopConfig::default()
    };
    let mut memoryless = memory.clone();
    Arm::Hymes.configure(&mut memory);
    Arm::Hierarchical.configure(&mut memoryless);
    // With its memory the program moves on once it saw the cup and stays there.
    let kept = &fixture_on_toy("glimpse", "toy-glimpse", &memory)[0];
    let active = active_after(kept);
    let first = active.iter().position(|a| *a == 1).expect("it saw the cup");
    assert!(active[first..].iter().all(|a| *a == 1), "{active:?}");
    assert!(
        kept.steps.iter().skip(first + 2).any(|s| !cup_in_view(s)),
        "the cup goes out of view while the memory keeps the stage"
    );
    // Chosen afresh every step, the stage is `wait` exactly at the steps whose own observation
    // shows the cup, and back at `see the cup` once it is gone: nothing of an earlier step counts.
    let chosen = &fixture_on_toy("glimpse", "toy-glimpse", &memoryless)[0];
    let in_view: Vec<bool> = chosen.steps.iter().map(cup_in_view).collect();
    assert!(in_view.contains(&true) && in_view.contains(&false));
    let active = active_after(chosen);
    for (k, (a, seen)) in active.iter().zip(&in_view).enumerate() {
        assert_eq!(
            *a == 1,
            *seen,
            "control step {k}: active {a}, cup in view {seen}"
        );
    }
    let back = in_view.iter().rposition(|v| *v).expect("seen") + 1;
    assert!(back < active.len() && active[back] == 0, "{active:?}");
    // It leaves `wait` as well as entering it, each a transition.
    assert!(
        chosen.outcome.transitions.len() >= 2,
        "{:?}",
        chosen.outcome.transitions
    );
}

/// A perception that never reports anything: the program is blind.
struct Blind;

impl hymes_loop::Perception for Blind {
    fn perceive(&mut self, _step: u32, _view: &CameraView) -> hymes_loop::Percept {
        hymes_loop::Percept::default()
    }
}

struct BlindFactory {
    started: AtomicUsize,
}

impl hymes_loop::PerceptionFactory for BlindFactory {
    fn start(&self, _seed: u64) -> Box<dyn hymes_loop::Perception> {
        self.started.fetch_add(1, Ordering::SeqCst);
        Box::new(Blind)
    }
}

/// The arena policy's folder, counting what the loop asks of it.
struct CountingPolicy {
    source: hymes_policy::PolicySource,
    specs: AtomicUsize,
    opened: AtomicUsize,
}

impl hymes_loop::PolicyFactory for CountingPolicy {
    fn spec(&self) -> Result<hymes_policy::PolicySpec, hymes_loop::LoopError> {
        self.specs.fetch_add(1, Ordering::SeqCst);
        self.source.spec()
    }
    fn open(&self) -> Result<Box<dyn hymes_policy::MotorPolicy>, hymes_loop::LoopError> {
        self.opened.fetch_add(1, Ordering::SeqCst);
        self.source.open()
    }
    fn describe(&self) -> String {
        format!("counting {}", self.source)
    }
}

#[test]
fn a_run_uses_the_backends_its_caller_composed() {
    let config = LoopConfig {
        record_steps: true,
        workers: 1,
        ..LoopConfig::default()
    };
    let policy = CountingPolicy {
        source: hymes_policy::PolicySource::Folder(hymes_policy::arena_policy_dir()),
        specs: AtomicUsize::new(0),
        opened: AtomicUsize::new(0),
    };
    let perception = BlindFactory {
        started: AtomicUsize::new(0),
    };
    let setup = RunSetup {
        simulator: &ToySimulator,
        backends: hymes_loop::Backends {
            policy: &policy,
            perception: &perception,
            vlm: &config.vlm,
        },
        program: None,
        mode: Mode::Baseline,
        actor: Actor::Expert,
        config: &config,
    };
    let mut finished = Vec::new();
    run(setup, &jobs(&[toy("toy")], None, 0), |f| {
        finished.push(f.clone())
    })
    .expect("runs");
    assert_eq!(finished.len(), 2);
    // The cup comes into view at step 6 (the first test), but this perception reports nothing.
    for f in &finished {
        assert!(f.steps.iter().any(|s| s.arena_step >= CUP_AT));
        assert!(f.steps.iter().all(|s| s.observation.keypoints.is_empty()));
    }
    assert_eq!(
        perception.started.load(Ordering::SeqCst),
        2,
        "one per episode"
    );
    assert_eq!(
        policy.specs.load(Ordering::SeqCst),
        1,
        "one worker asked once"
    );
    assert_eq!(
        policy.opened.load(Ordering::SeqCst),
        0,
        "the expert acts: no session"
    );
}
