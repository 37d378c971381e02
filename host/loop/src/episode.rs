//! One episode in flight: the control step of paper eqs. 3-6 over the seams.
//!
//! Per control step: select (C) -> ground -> guided sampling (eq. 8, eq. 9's schedule, in the
//! worker) -> safety envelope -> execute the first rows -> perceive -> PACE evidence -> the stage
//! switch (verify -> k-of-w vote -> update, [`stage_switch`](crate::stage_switch)). A program
//! error ends that episode as a failure with its reason (the arm holds where it is); the run goes
//! on.
//!
//! An episode is four parts that do not reach into each other:
//! - [`World`]: the environment (what the robot senses and does), perception (keypoints of what
//!   the cameras have shown) and the scorer (ground truth, for the outcome, the simulated VLM,
//!   the expert arm and the oracle judge's events only: nothing else from it reaches the program
//!   or the policy);
//! - [`Judge`]: PACE's vote and the VLM traffic;
//! - [`Steering`]: the selected constraint, the noise stream and eq. 9's schedule state;
//! - [`Ledger`]: what is recorded (steps, digest, transitions, costs, the end).

use std::collections::VecDeque;
use std::sync::Arc;

use hymes_env::{ActionSpace, Environment, Perception, Scorer, SimulatedDetector, VlmTruth};
use hymes_policy::constraint as native;
use hymes_policy::{
    ActionAdapter, AdaptiveSchedule, CameraNeed, Objective, PolicySpec, RgbFrame, Rng,
    SafetyEnvelope, ScheduleState, Verdict,
};
use hymes_runtime::types::{self as wit, Constraint, Evidence, Memory, Observation};
use hymes_runtime::{Program, ProgramError};
use sha2::{Digest, Sha256};

use crate::config::{Actor, Prompt, StageChoice, VlmBackend};
use crate::oracle::StageJudge;
use crate::record::{EpisodeMeta, EpisodeOutcome, Failure, Mode, QueryRecord, StepRecord};
use crate::job::{Finished, Job, LoopError, RunSetup};
use crate::stage_switch::{Oracle, OracleTruth, SwitchError, evidence_for, stage_switch};
use crate::vlm::{Vlm, VlmQuery};
use crate::{Pace, PaceConfig};

/// A sampled chunk, denormalised, with R on it and the lambda it was steered with.
pub(crate) struct Sampled {
    pub chunk: Vec<f64>,
    pub value: Option<f64>,
    pub lambda: Option<f64>,
}

/// Mixes a job into a 64-bit seed for one of its random streams.
fn stream_seed(job: &Job, stream: &str) -> u64 {
    let mut h = Sha256::new();
    h.update(job.task.id.as_bytes());
    h.update(job.task.instruction.as_bytes());
    h.update(job.seed.to_le_bytes());
    h.update(stream.as_bytes());
    let d = h.finalize();
    u64::from_le_bytes([d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]])
}

/// The world of one episode, behind its three seams.
struct World {
    env: Box<dyn Environment>,
    perception: Box<dyn Perception>,
    scorer: Box<dyn Scorer>,
}

impl World {
    /// o_t: the robot's proprioception and what perception reports of the cameras now.
    fn observe(&mut self) -> Observation {
        let step = self.env.step_index();
        let percept = self.perception.perceive(step, &self.env.camera());
        crate::convert::observation(step, self.env.time_s(), &self.env.proprio(), &percept)
    }

    /// The scorer's stages with their progress (reports, traces and the oracle judge only).
    fn truth(&self) -> Vec<(String, bool)> {
        self.scorer.stages()
    }

    /// Whether each stage's check holds now (traces and the oracle judge only).
    fn truth_now(&self) -> Vec<bool> {
        self.scorer.stages_now()
    }
}

/// PACE's vote and the VLM traffic of one episode.
struct Judge {
    pace: Pace,
    /// The oracle judge's vote over its judgments (used when the run's judge is the oracle).
    oracle: Pace,
    vlm: Option<Box<dyn Vlm>>,
    /// Recent frames for a VLM that looks at images (up to five).
    frames: VecDeque<Vec<u8>>,
    /// The active stage and the control step it became active at: an answer belongs to the stage
    /// active when its question was asked, and only while that visit of the stage lasts.
    stage: (u32, u32),
    /// The newest answer for the active stage not yet handed to `verify` (answers arrive at any
    /// step; queries come every `query_every` steps).
    verdict: Option<wit::VlmVerdict>,
}

/// What steers this step's chunk.
pub(crate) struct Steering {
    pub(crate) noise: Rng,
    schedule_state: ScheduleState,
    residual: f64,
    residual_stage: Option<u32>,
    /// R_t this step, as selected (shared with the step records, and kept from the step before
    /// when the program selected the same again) and as grounded.
    constraint: Option<Arc<Constraint>>,
    pub(crate) native: Option<native::Constraint>,
}

/// What the episode records and how it ended.
struct Ledger {
    meta: EpisodeMeta,
    steps: Vec<StepRecord>,
    record_steps: bool,
    digest: Sha256,
    transitions: Vec<(u32, String)>,
    failure: Option<Failure>,
    ended: Option<&'static str>,
    reported: bool,
    fuel_peak: u64,
    memory_peak: usize,
    held_chunks: u32,
    clamped_chunks: u32,
}

/// One episode in flight.
pub(crate) struct Slot {
    pub(crate) job: Job,
    world: World,
    /// The episode's program instance, which holds its memory s_t.
    program: Option<Program>,
    /// s_t as the loop shares it with the records: the program's memory, copied only when it
    /// changed (init, an update that changed it), so the steps of an unchanged memory hold one
    /// copy.
    memory: Option<Arc<Memory>>,
    judge: Judge,
    pub(crate) steering: Steering,
    /// o_t: the program's view now.
    observation: Observation,
    /// Filled by execute, read by verify_and_update.
    pending: Option<StepRecord>,
    /// Proprioception of the rows executed this step.
    proprio: Vec<wit::Proprio>,
    executed_chunk: Option<wit::Chunk>,
    control_step: u32,
    /// What the policy is told, and where the active stage comes from (the run's settings).
    prompt: Prompt,
    stage_choice: StageChoice,
    ledger: Ledger,
}

impl Slot {
    pub(crate) fn start(
        job: &Job,
        program: Option<Program>,
        setup: RunSetup<'_>,
    ) -> Result<Slot, LoopError> {
        let config = setup.config;
        let parts =
            setup
                .simulator
                .episode(&job.task, job.seed)
                .map_err(|e| LoopError::Environment {
                    task: job.task.id.clone(),
                    seed: job.seed,
                    message: e.to_string(),
                })?;
        let mut world = World {
            env: parts.environment,
            perception: Box::new(SimulatedDetector::new(
                config.perception,
                stream_seed(job, "perception"),
            )),
            scorer: parts.scorer,
        };
        let observation = world.observe();
        // The memoryless chooser asks no VLM: an answer arrives steps after its question, about
        // one stage, and the chooser keeps nothing from one step to the next.
        let vlm: Option<Box<dyn Vlm>> = match (setup.mode, config.stage_choice) {
            (Mode::Baseline, _) | (_, StageChoice::Memoryless) => None,
            (Mode::Hymes, StageChoice::Memory) => config.vlm.start(stream_seed(job, "vlm")),
        };
        let meta = EpisodeMeta {
            index: job.index,
            task: job.task.id.clone(),
            category: job.task.category.clone(),
            instruction: job.task.instruction.clone(),
            seed: job.seed,
            mode: setup.mode,
            stages: world.truth().into_iter().map(|(name, _)| name).collect(),
            first_observation: observation.clone(),
            initial_memory: None,
        };
        let mut slot = Slot {
            job: job.clone(),
            world,
            program: if setup.mode == Mode::Hymes {
                program
            } else {
                None
            },
            memory: None,
            judge: Judge {
                pace: Pace::new(config.pace.clone()),
                oracle: Pace::new(PaceConfig::default()),
                vlm,
                frames: VecDeque::new(),
                stage: (0, 0),
                verdict: None,
            },
            steering: Steering {
                noise: Rng::new(stream_seed(job, "noise")),
                schedule_state: ScheduleState::default(),
                residual: 0.0,
                residual_stage: None,
                constraint: None,
                native: None,
            },
            observation,
            pending: None,
            proprio: Vec::new(),
            executed_chunk: None,
            control_step: 0,
            prompt: config.prompt,
            stage_choice: config.stage_choice,
            ledger: Ledger {
                meta,
                steps: Vec::new(),
                record_steps: config.record_steps,
                digest: Sha256::new(),
                transitions: Vec::new(),
                failure: None,
                ended: None,
                reported: false,
                fuel_peak: 0,
                memory_peak: 0,
                held_chunks: 0,
                clamped_chunks: 0,
            },
        };
        if let Some(program) = slot.program.as_mut() {
            match program.init(&job.task.instruction, &slot.observation) {
                Ok(memory) => {
                    let memory = Arc::new(memory.clone());
                    slot.ledger.meta.initial_memory = Some(Arc::clone(&memory));
                    slot.memory = Some(memory);
                }
                Err(e) => slot.fail(&e),
            }
            slot.note_cost();
        }
        if slot.stage_choice == StageChoice::Memoryless && slot.memory.is_some() {
            let rows = vec![crate::convert::proprio(&slot.world.env.proprio())];
            let observation = slot.observation.clone();
            slot.choose_memoryless(&observation, rows, setup);
        }
        Ok(slot)
    }

    /// The hierarchical arm's stage choice on `observation` (with `rows`, the proprioception of
    /// the rows just executed): the program from `init` on this observation, advanced through
    /// its plan while each stage's own check holds on this step's evidence, under the run's
    /// PACE sources (no VLM, no vote). Returns whether the active stage changed; a program
    /// error ends the episode.
    fn choose_memoryless(
        &mut self,
        observation: &Observation,
        rows: Vec<wit::Proprio>,
        setup: RunSetup<'_>,
    ) -> bool {
        let Some(program) = self.program.as_mut() else {
            return false;
        };
        let before = self.memory.as_ref().map(|m| m.active);
        let evidence = Evidence {
            step: self.world.env.step_index(),
            proprio: rows,
            chunks: self.executed_chunk.clone().into_iter().collect(),
            keypoints: observation.keypoints.clone(),
            vlm: None,
        };
        let chosen = crate::stage_switch::memoryless_stage(
            program,
            &self.job.task.instruction,
            observation,
            &evidence,
            setup.config.pace.sources,
        );
        self.note_cost();
        match chosen {
            Ok(memory) => {
                let changed = before != Some(memory.active);
                self.memory = Some(crate::record::share(self.memory.as_ref(), &memory));
                changed
            }
            Err(e) => {
                self.fail(&e);
                false
            }
        }
    }

    pub(crate) fn live(&self) -> bool {
        self.ledger.ended.is_none()
    }

    pub(crate) fn action_space(&self) -> ActionSpace {
        self.world.env.action_space()
    }

    /// The policy's observation now.
    pub(crate) fn policy_input(&self) -> Vec<f32> {
        self.world.env.policy_input()
    }

    /// The instruction the policy is given now: the task instruction under [`Prompt::Task`]
    /// (the paper's protocol, every arm but the prompted ones); under [`Prompt::Stage`] the
    /// active stage's sub-instruction when the program gives a non-empty one, else the task
    /// instruction (a failed init, a finished plan, a stage without words).
    pub(crate) fn policy_instruction(&self) -> &str {
        self.prompt.words(self.memory(), &self.job.task.instruction)
    }

    /// s_t, as the program holds it (none in the baseline, or when init failed).
    fn memory(&self) -> Option<&Memory> {
        self.memory.as_deref()
    }

    fn stage_index(&self) -> Option<u32> {
        self.memory().map(|m| m.active)
    }

    fn note_cost(&mut self) {
        if let Some(p) = &self.program {
            let last = p.last_call();
            self.ledger.fuel_peak = self.ledger.fuel_peak.max(last.fuel_used);
            self.ledger.memory_peak = self.ledger.memory_peak.max(last.memory_bytes);
        }
    }

    /// This step's grounded constraint, and the program that serves its custom reward.
    pub(crate) fn constraint_and_program(
        &mut self,
    ) -> (Option<&native::Constraint>, Option<&mut Program>) {
        (self.steering.native.as_ref(), self.program.as_mut())
    }

    /// A program call outside the slot's own (its reward, called while sampling) failed: the
    /// episode ends with it.
    pub(crate) fn program_failed(&mut self, e: &ProgramError) {
        self.note_cost();
        self.fail(e);
    }

    fn fail(&mut self, e: &ProgramError) {
        self.fail_with(e.kind(), e.to_string());
    }

    fn fail_with(&mut self, kind: &str, message: String) {
        self.ledger.failure = Some(Failure {
            control_step: self.control_step,
            kind: kind.into(),
            message,
        });
        // The arm holds its position: nothing more is executed.
        self.ledger.ended = Some("failure");
    }

    /// R_t = C(s_t, o_t, l), grounded on o_t's keypoints.
    pub(crate) fn select(&mut self, mode: Mode) {
        let previous = self.steering.constraint.take();
        self.steering.native = None;
        if mode == Mode::Baseline {
            return;
        }
        let Some(program) = self.program.as_mut().filter(|p| p.memory().is_some()) else {
            return;
        };
        let selected = program.select(&self.observation, &self.job.task.instruction);
        self.note_cost();
        match selected {
            Ok(c) => match crate::ground(&c, &self.observation.keypoints) {
                Ok(n) => {
                    self.steering.native = Some(n);
                    self.steering.constraint = Some(match previous {
                        Some(p) if *p == c => p,
                        _ => Arc::new(c),
                    });
                }
                Err(e) => self.fail_with("ground", e.to_string()),
            },
            Err(e) => self.fail(&e),
        }
    }

    /// Eq. 9's lambda for this step's constraint (None when nothing steers), measuring the
    /// residual at the held arm when a stage starts.
    pub(crate) fn lambda(
        &mut self,
        adapter: &ActionAdapter,
        spec: &PolicySpec,
        schedule: &AdaptiveSchedule,
    ) -> Option<f64> {
        let stage = self.stage_index()?;
        let hold = spec.widen(&self.world.env.hold());
        let s = &mut self.steering;
        // A program reward steers too (its residual is not measured here: the program's reward
        // runs only where the sampler needs it).
        let c = s
            .native
            .as_ref()
            .filter(|c| !c.terms.is_empty() || c.custom.is_some())?;
        if s.residual_stage != Some(stage) {
            s.residual = residual_at_hold(c, adapter, spec, &hold);
            s.residual_stage = Some(stage);
        }
        Some(s.schedule_state.lambda(schedule, stage, s.residual))
    }

    /// The policy server failed while serving this episode: it ends (the arm holds).
    pub(crate) fn policy_failed(&mut self, message: &str) {
        self.fail_with("policy-server", message.to_string());
    }

    /// The robot's state as a remote policy reads it: the action-space row that holds the arm
    /// (SO-101: five joints, then the jaw, radians).
    pub(crate) fn policy_state(&self) -> Vec<f64> {
        self.world.env.hold()
    }

    /// One frame per camera the policy names. The environment's scene camera serves each (the
    /// arena has one), resized to the size asked for (nearest pixel) when it differs.
    pub(crate) fn policy_frames(&self, cameras: &[CameraNeed]) -> Result<Vec<RgbFrame>, String> {
        let frame = self
            .world
            .env
            .frame_rgb()
            .ok_or("the policy needs camera frames and the environment renders none")?;
        Ok(cameras
            .iter()
            .map(|c| resize_nearest(&frame, c.width, c.height))
            .collect())
    }

    /// Envelope, execute, perceive.
    pub(crate) fn execute(
        &mut self,
        sampled: Option<Sampled>,
        horizon: usize,
        dim: usize,
        envelope: &SafetyEnvelope,
        setup: RunSetup<'_>,
    ) {
        let rows = setup.config.execute_steps.clamp(1, horizon.max(1));
        let current = self.world.env.hold();
        let expert = match (&sampled, setup.actor) {
            (None, Actor::Expert) => self.world.scorer.expert(rows),
            _ => None,
        };
        let (sampled_chunk, value, lambda, executed, verdict) = match (sampled, expert) {
            (Some(s), _) => {
                let head: Vec<f64> = s.chunk.iter().copied().take(rows * dim).collect();
                let enveloped = envelope.apply(&current, &head);
                (
                    s.chunk,
                    s.value,
                    s.lambda,
                    enveloped.chunk,
                    enveloped.verdict,
                )
            }
            (None, Some(out)) => (out.clone(), None, None, out, Verdict::Passed),
            (None, None) => {
                let held: Vec<f64> = current.iter().copied().cycle().take(rows * dim).collect();
                (held.clone(), None, None, held, Verdict::Passed)
            }
        };
        let envelope_note = match &verdict {
            Verdict::Passed => "passed".to_string(),
            Verdict::Clamped { changed } => {
                self.ledger.clamped_chunks += 1;
                format!("clamped {changed}")
            }
            Verdict::Held { reason } => {
                self.ledger.held_chunks += 1;
                format!("held: {reason}")
            }
        };
        if let Some(v) = value {
            self.steering.residual = -v;
        }
        self.proprio.clear();
        let mut observation = None;
        for row in executed.chunks(dim.max(1)) {
            if self.world.env.step_limit_reached() {
                break;
            }
            self.world.env.execute(row);
            self.proprio
                .push(crate::convert::proprio(&self.world.env.proprio()));
            // The cameras run at the control rate: perception sees every executed step.
            observation = Some(self.world.observe());
        }
        let observation = observation.unwrap_or_else(|| self.world.observe());
        self.executed_chunk = Some(wit::Chunk {
            horizon: (executed.len() / dim.max(1)) as u32,
            dim: dim as u32,
            values: executed.iter().map(|v| *v as f32).collect(),
        });
        let frame = match setup.config.frame_every {
            Some(every)
                if setup.config.record_steps && self.control_step.is_multiple_of(every.max(1)) =>
            {
                self.world.env.frame_png()
            }
            _ => None,
        };
        let proprio = self.world.env.proprio();
        self.pending = Some(StepRecord {
            control_step: self.control_step,
            arena_step: self.world.env.step_index(),
            time_s: self.world.env.time_s(),
            executed,
            sampled: sampled_chunk,
            envelope: envelope_note,
            joints: self.world.env.hold(),
            ee_position: proprio.ee_position_m,
            gripper: proprio.gripper,
            memory: self.memory.clone(),
            constraint: self.steering.constraint.clone(),
            constraint_value: value,
            lambda,
            query: None,
            event: false,
            memory_after: None,
            observation,
            truth: Vec::new(),
            truth_now: Vec::new(),
            oracle: None,
            frame,
        });
    }

    /// VLM traffic for the active stage: the answers that arrived, the verdict for this stage's
    /// question when a query is due (the newest answer asked during this visit of the stage, with
    /// the step it was asked at), and a new question when one is due.
    fn vlm_traffic(
        &mut self,
        active: u32,
        stage: &wit::Stage,
        setup: RunSetup<'_>,
    ) -> (
        Vec<crate::VlmAnswer>,
        Option<wit::VlmVerdict>,
        Option<String>,
    ) {
        let step = self.control_step;
        let Some(vlm) = self.judge.vlm.as_mut() else {
            return (Vec::new(), None, None);
        };
        if self.judge.stage.0 != active {
            self.judge.stage = (active, step);
            self.judge.verdict = None;
        }
        let answers = vlm.poll(step);
        let began = self.judge.stage.1;
        let fresh = answers
            .iter()
            .filter(|a| {
                a.stage == active
                    && a.asked_step >= began
                    && Some(&a.question) == stage.verify.question.as_ref()
            })
            .filter_map(|a| {
                a.done.map(|done| wit::VlmVerdict {
                    question: a.question.clone(),
                    asked_at: a.asked_at,
                    done,
                    confidence: a.confidence,
                })
            })
            .max_by_key(|v| v.asked_at);
        if let Some(v) = fresh
            && self
                .judge
                .verdict
                .as_ref()
                .is_none_or(|held| held.asked_at <= v.asked_at)
        {
            self.judge.verdict = Some(v);
        }
        let verdict = if self.judge.pace.due(step) {
            self.judge.verdict.take()
        } else {
            None
        };
        let mut asked = None;
        if let Some(question) = &stage.verify.question
            && self.judge.pace.due(step)
            && step.is_multiple_of(setup.config.vlm_every.max(1))
        {
            // The simulated VLM's answer comes from what a camera could see of this stage now.
            let truth = match &setup.config.vlm {
                VlmBackend::Simulated(_) => self.world.scorer.vlm_truth(&stage.name),
                _ => VlmTruth::Unknown,
            };
            let frames = match &setup.config.vlm {
                VlmBackend::OpenAi(_) => {
                    if let Some(png) = self.world.env.frame_png() {
                        self.judge.frames.push_back(png);
                    }
                    while self.judge.frames.len() > 5 {
                        self.judge.frames.pop_front();
                    }
                    self.judge.frames.iter().cloned().collect()
                }
                _ => Vec::new(),
            };
            vlm.ask(VlmQuery {
                step,
                asked_at: self.world.env.step_index(),
                stage: active,
                question: question.clone(),
                frames,
                truth,
            });
            asked = Some(question.clone());
        }
        (answers, verdict, asked)
    }

    /// PACE evidence -> the stage switch (V -> vote -> U).
    pub(crate) fn verify_and_update(&mut self, setup: RunSetup<'_>) {
        let Some(mut record) = self.pending.take() else {
            return;
        };
        let step = self.control_step;
        // A handle on s_t, not a copy: the active stage is read from it while the slot changes.
        let current = self.memory.clone();
        let Some((current, stage)) = current
            .as_ref()
            .and_then(|m| Some((m, m.plan.get(m.active as usize)?)))
        else {
            self.push(record);
            return;
        };
        let active = current.active;
        if self.stage_choice == StageChoice::Memoryless {
            // No memory to switch: the next step's stage is chosen afresh from what this step
            // left in view.
            let rows = std::mem::take(&mut self.proprio);
            if self.choose_memoryless(&record.observation, rows, setup) {
                self.ledger.transitions.push((step, stage.name.clone()));
            }
            self.executed_chunk = None;
            record.memory_after = self.memory.clone();
            self.push(record);
            return;
        }
        let (answers, verdict, asked) = self.vlm_traffic(active, stage, setup);
        let evidence = self.judge.pace.due(step).then(|| {
            evidence_for(
                stage,
                Evidence {
                    step: record.arena_step,
                    proprio: std::mem::take(&mut self.proprio),
                    chunks: self.executed_chunk.take().into_iter().collect(),
                    keypoints: record.observation.keypoints.clone(),
                    vlm: verdict,
                },
            )
        });
        // The oracle judge reads the scorer's truth after this step's execution.
        let truth = match setup.config.judge {
            StageJudge::Oracle => Some((self.world.truth(), self.world.truth_now())),
            StageJudge::Pace => None,
        };
        let Some(program) = self.program.as_mut() else {
            self.push(record);
            return;
        };
        let switched = stage_switch(
            program,
            current,
            &mut self.judge.pace,
            stage,
            evidence.as_ref(),
            &record.observation,
            truth.as_ref().map(|(stages, now)| Oracle {
                truth: OracleTruth { stages, now },
                vote: &mut self.judge.oracle,
            }),
        );
        self.note_cost();
        let query_record = |query: Option<crate::stage_switch::Query>| {
            query
                .zip(evidence.clone())
                .map(|(q, evidence)| QueryRecord {
                    evidence,
                    judgment: q.judgment,
                    vlm_asked: asked.clone(),
                    vlm_answers: answers.clone(),
                    decision: q.decision,
                })
        };
        match switched {
            Ok(s) => {
                if s.next.active != active {
                    self.ledger.transitions.push((step, stage.name.clone()));
                }
                record.query = query_record(s.query);
                record.event = s.event;
                record.oracle = s.oracle;
                self.memory = Some(Arc::clone(&s.next));
                record.memory_after = Some(s.next);
            }
            Err(SwitchError::Verify(e)) => self.fail(&e),
            Err(SwitchError::Update {
                error,
                query,
                event,
                oracle,
            }) => {
                record.query = query_record(query);
                record.event = event;
                record.oracle = oracle;
                self.fail(&error);
            }
        }
        self.push(record);
    }

    /// Digest and keep a finished step, advance the clock, decide whether the episode ends.
    fn push(&mut self, mut record: StepRecord) {
        record.truth = self.world.truth();
        record.truth_now = self.world.truth_now();
        let ledger = &mut self.ledger;
        for v in &record.executed {
            ledger.digest.update(v.to_le_bytes());
        }
        ledger.digest.update([u8::from(record.event)]);
        if let Some(m) = &record.memory_after {
            ledger.digest.update(m.active.to_le_bytes());
        }
        self.observation = record.observation.clone();
        if self.ledger.ended.is_none()
            && let Some(fault) = self.world.env.fault()
        {
            // A real arm that faulted holds; nothing more executes.
            self.fail_with("robot", fault);
        }
        if self.ledger.ended.is_none() {
            // The goal predicate ends both arms' episodes; "plan done" is the program's own claim,
            // scored by the same predicate.
            if self.world.scorer.goal_reached() {
                self.ledger.ended = Some("goal");
            } else if self
                .memory()
                .is_some_and(|m| m.active as usize >= m.plan.len())
            {
                self.ledger.ended = Some("plan done");
            } else if self.world.env.step_limit_reached() {
                self.ledger.ended = Some("step limit");
            }
        }
        self.control_step += 1;
        if self.ledger.record_steps {
            self.ledger.steps.push(record);
        }
    }

    pub(crate) fn finish_if_done(&mut self, setup: RunSetup<'_>) -> Option<Finished> {
        let ended = self.ledger.ended?;
        if self.ledger.reported {
            return None;
        }
        self.ledger.reported = true;
        let digest: String = std::mem::take(&mut self.ledger.digest)
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        let scorer = &self.world.scorer;
        let outcome = EpisodeOutcome {
            index: self.job.index,
            task: self.job.task.id.clone(),
            category: self.job.task.category.clone(),
            seed: self.job.seed,
            mode: setup.mode,
            csr: scorer.csr(),
            tsr: if scorer.goal_reached() { 1.0 } else { 0.0 },
            stages: scorer.stages(),
            memory_stage: scorer.memory_stage().map(|k| k as u32),
            control_steps: self.control_step,
            arena_steps: self.world.env.step_index(),
            ended: ended.into(),
            failure: self.ledger.failure.clone(),
            transitions: std::mem::take(&mut self.ledger.transitions),
            fuel_peak: self.ledger.fuel_peak,
            episode_fuel: self.program.as_ref().map_or(0, |p| p.episode_use().fuel),
            memory_peak: self.ledger.memory_peak,
            held_chunks: self.ledger.held_chunks,
            clamped_chunks: self.ledger.clamped_chunks,
            digest,
        };
        let steps = std::mem::take(&mut self.ledger.steps);
        self.program = None;
        self.memory = None;
        self.judge.vlm = None;
        Some(Finished {
            meta: self.ledger.meta.clone(),
            steps,
            outcome,
        })
    }
}

/// c = -R of the chunk that holds the arm at `hold` (a row of the field's width) for the whole
/// horizon: eq. 9's residual when a stage starts (0 when R cannot be computed there).
pub(crate) fn residual_at_hold(
    constraint: &native::Constraint,
    adapter: &ActionAdapter,
    spec: &PolicySpec,
    hold: &[f64],
) -> f64 {
    let norm = &spec.normalization;
    let objective = Objective {
        constraint,
        adapter,
        normalization: norm,
    };
    let held: Vec<f64> = hold
        .iter()
        .copied()
        .cycle()
        .take(spec.horizon * hold.len())
        .collect();
    -objective
        .value(&norm.normalize(&held), spec.horizon, None)
        .unwrap_or(0.0)
}

/// `frame` at `width` x `height`, nearest pixel.
fn resize_nearest(frame: &hymes_env::Frame, width: u32, height: u32) -> RgbFrame {
    RgbFrame {
        width: frame.width,
        height: frame.height,
        rgb: frame.rgb.clone(),
    }
    .resized(width, height)
}
