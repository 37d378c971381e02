//! One episode in the arena: the batched worker's driver over the [`Steering`] core.
//!
//! Per control step: select (C) -> ground -> guided sampling (eq. 8, eq. 9's schedule: the
//! core's [`Guide`], sampled by the worker with every live episode of its block) -> safety
//! envelope -> execute the first rows -> perceive -> PACE evidence -> the stage switch (verify ->
//! k-of-w vote -> update). The control step and the stage switch are the core's; what is the
//! arena's is here. A program error ends that episode as a failure with its reason (the arm
//! holds where it is); the run goes on.
//!
//! An episode is four parts that do not reach into each other:
//! - [`World`]: the environment (what the robot senses and does), perception (keypoints of what
//!   the cameras have shown) and the scorer (ground truth, for the outcome, the simulated VLM,
//!   the expert arm and the oracle judge's events only: nothing else from it reaches the program
//!   or the policy);
//! - [`Steering`]: the program, its memory, PACE's vote, the noise stream, eq. 9's schedule state
//!   and the selected constraint (crate::steering);
//! - [`VlmTraffic`]: the VLM's questions and answers;
//! - [`Ledger`]: what is recorded (steps, digest, costs, the end).

use std::collections::VecDeque;

use hymes_env::{ActionSpace, Environment, Perception, Scorer, VlmTruth};
use hymes_policy::{ActionAdapter, CameraNeed, PolicySpec, RgbFrame, SafetyEnvelope, Verdict};
use hymes_runtime::types::{self as wit, Evidence, Observation};
use hymes_runtime::{Program, ProgramError};
use sha2::{Digest, Sha256};

use crate::config::{Actor, StageChoice};
use crate::job::{Finished, Job, LoopError, RunSetup};
use crate::oracle::StageJudge;
use crate::record::{EpisodeMeta, EpisodeOutcome, Failure, Mode, StepRecord};
use crate::stage_switch::OracleTruth;
use crate::steering::{
    After, Guide, Rules, Sampled, Steering, StepChunk, StepError, Traffic, held,
};
use crate::vlm::{Vlm, VlmAnswer, VlmQuery};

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

/// The VLM traffic of one episode.
struct VlmTraffic {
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

/// What the episode records and how it ended.
struct Ledger {
    meta: EpisodeMeta,
    steps: Vec<StepRecord>,
    record_steps: bool,
    digest: Sha256,
    failure: Option<Failure>,
    ended: Option<&'static str>,
    reported: bool,
    held_chunks: u32,
    clamped_chunks: u32,
}

/// One episode in flight.
pub(crate) struct Slot {
    job: Job,
    world: World,
    /// The control step and the stage switch, over the episode's program instance.
    steering: Steering,
    traffic: VlmTraffic,
    /// o_t: the program's view now.
    observation: Observation,
    /// Filled by execute, read by verify_and_update.
    pending: Option<StepRecord>,
    /// Proprioception of the rows executed this step.
    proprio: Vec<wit::Proprio>,
    executed_chunk: Option<wit::Chunk>,
    /// Where the active stage comes from (the run's setting).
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
            perception: setup
                .backends
                .perception
                .start(stream_seed(job, "perception")),
            scorer: parts.scorer,
        };
        let observation = world.observe();
        // The memoryless chooser asks no VLM: an answer arrives steps after its question, about
        // one stage, and the chooser keeps nothing from one step to the next.
        let vlm: Option<Box<dyn Vlm>> = match (setup.mode, config.stage_choice) {
            (Mode::Baseline, _) | (_, StageChoice::Memoryless) => None,
            (Mode::Hymes, StageChoice::Memory) => setup.backends.vlm.start(stream_seed(job, "vlm")),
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
        let steering = Steering::new(
            if setup.mode == Mode::Hymes {
                program
            } else {
                None
            },
            &job.task.instruction,
            stream_seed(job, "noise"),
            Rules {
                pace: config.pace.clone(),
                schedule: config.schedule,
                options: config.options,
                prompt: config.prompt,
            },
        );
        let mut slot = Slot {
            job: job.clone(),
            world,
            steering,
            traffic: VlmTraffic {
                vlm,
                frames: VecDeque::new(),
                stage: (0, 0),
                verdict: None,
            },
            observation,
            pending: None,
            proprio: Vec::new(),
            executed_chunk: None,
            stage_choice: config.stage_choice,
            ledger: Ledger {
                meta,
                steps: Vec::new(),
                record_steps: config.record_steps,
                digest: Sha256::new(),
                failure: None,
                ended: None,
                reported: false,
                held_chunks: 0,
                clamped_chunks: 0,
            },
        };
        match slot.steering.init(&slot.observation) {
            Ok(memory) => slot.ledger.meta.initial_memory = memory,
            Err(e) => slot.fail(&e),
        }
        if slot.stage_choice == StageChoice::Memoryless && slot.steering.memory().is_some() {
            let rows = vec![crate::convert::proprio(&slot.world.env.proprio())];
            let evidence = slot.memoryless_evidence(&slot.observation, rows);
            let observation = slot.observation.clone();
            if let Err(e) = slot.steering.choose_memoryless(&observation, &evidence) {
                slot.fail(&e);
            }
        }
        Ok(slot)
    }

    /// The evidence of the hierarchical arm's stage choice on `observation` (with `rows`, the
    /// proprioception of the rows just executed): this one step's, nothing from an earlier one.
    fn memoryless_evidence(&self, observation: &Observation, rows: Vec<wit::Proprio>) -> Evidence {
        Evidence {
            step: self.world.env.step_index(),
            proprio: rows,
            chunks: self.executed_chunk.clone().into_iter().collect(),
            keypoints: observation.keypoints.clone(),
            vlm: None,
        }
    }

    pub(crate) fn live(&self) -> bool {
        self.ledger.ended.is_none()
    }

    /// The episode's seed (which row of a fixed batch it samples in).
    pub(crate) fn seed(&self) -> u64 {
        self.job.seed
    }

    pub(crate) fn action_space(&self) -> ActionSpace {
        self.world.env.action_space()
    }

    /// The policy's observation now.
    pub(crate) fn policy_input(&self) -> Vec<f32> {
        self.world.env.policy_input()
    }

    /// The instruction the policy is given now: the task instruction under
    /// [`Prompt::Task`](crate::Prompt) (the paper's protocol, every arm but the prompted ones);
    /// under `Prompt::Stage` the active stage's sub-instruction when the program gives a
    /// non-empty one, else the task instruction (a failed init, a finished plan, a stage without
    /// words).
    pub(crate) fn policy_instruction(&self) -> &str {
        self.steering.policy_instruction()
    }

    /// What this episode gives the sampler this step, for a policy of `spec` (the core's
    /// [`Guide`]: noise, lambda, guidance, the program's reward), measured from where the arm is.
    pub(crate) fn guide<'a>(
        &'a mut self,
        adapter: &'a ActionAdapter,
        spec: &'a PolicySpec,
    ) -> Guide<'a> {
        let hold = self.world.env.hold();
        self.steering.guide(&hold, adapter, spec)
    }

    /// A program call outside the slot's own (its reward, called while sampling) failed: the
    /// episode ends with it.
    pub(crate) fn program_failed(&mut self, e: &ProgramError) {
        self.steering.note_cost();
        self.fail(e);
    }

    fn fail(&mut self, e: &ProgramError) {
        self.fail_with(e.kind(), e.to_string());
    }

    fn fail_with(&mut self, kind: &str, message: String) {
        self.ledger.failure = Some(Failure {
            control_step: self.steering.control_step(),
            kind: kind.into(),
            message,
        });
        // The arm holds its position: nothing more is executed.
        self.ledger.ended = Some("failure");
    }

    fn step_failed(&mut self, e: StepError) {
        match e {
            StepError::Program(e) => self.fail(&e),
            StepError::Ground(e) => self.fail_with("ground", e.to_string()),
        }
    }

    /// R_t = C(s_t, o_t, l), grounded on o_t's keypoints (nothing in the baseline).
    pub(crate) fn select(&mut self) {
        if let Err(e) = self.steering.select(&self.observation) {
            self.step_failed(e);
        }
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
        let chunk = match (sampled, expert) {
            (Some(s), _) => self.steering.envelope(s, rows, dim, envelope, &current),
            (None, Some(out)) => StepChunk::unsteered(out.clone(), out),
            (None, None) => {
                let rows = held(&current, rows, dim);
                StepChunk::unsteered(rows.clone(), rows)
            }
        };
        match &chunk.verdict {
            Verdict::Passed => {}
            Verdict::Clamped { .. } => self.ledger.clamped_chunks += 1,
            Verdict::Held { .. } => self.ledger.held_chunks += 1,
        }
        self.proprio.clear();
        let mut observation = None;
        for row in chunk.executed.chunks(dim.max(1)) {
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
            horizon: (chunk.executed.len() / dim.max(1)) as u32,
            dim: dim as u32,
            values: chunk.executed.iter().map(|v| *v as f32).collect(),
        });
        let frame = match setup.config.frame_every {
            Some(every)
                if setup.config.record_steps
                    && self.steering.control_step().is_multiple_of(every.max(1)) =>
            {
                self.world.env.frame_png()
            }
            _ => None,
        };
        let proprio = self.world.env.proprio();
        let after = After {
            arena_step: self.world.env.step_index(),
            time_s: self.world.env.time_s(),
            joints: self.world.env.hold(),
            ee_position: proprio.ee_position_m,
            gripper: proprio.gripper,
            observation,
            frame,
        };
        self.pending = Some(self.steering.record(chunk, after));
    }

    /// VLM traffic for the active stage: the answers that arrived, the verdict for this stage's
    /// question when a query is `due` (the newest answer asked during this visit of the stage,
    /// with the step it was asked at), and a new question when one is due.
    fn vlm_traffic(
        &mut self,
        active: u32,
        stage: &wit::Stage,
        due: bool,
        setup: RunSetup<'_>,
    ) -> (Vec<VlmAnswer>, Option<wit::VlmVerdict>, Option<String>) {
        let step = self.steering.control_step();
        let traffic = &mut self.traffic;
        let Some(vlm) = traffic.vlm.as_mut() else {
            return (Vec::new(), None, None);
        };
        if traffic.stage.0 != active {
            traffic.stage = (active, step);
            traffic.verdict = None;
        }
        let answers = vlm.poll(step);
        let began = traffic.stage.1;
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
            && traffic
                .verdict
                .as_ref()
                .is_none_or(|held| held.asked_at <= v.asked_at)
        {
            traffic.verdict = Some(v);
        }
        let verdict = if due { traffic.verdict.take() } else { None };
        let mut asked = None;
        if let Some(question) = &stage.verify.question
            && due
            && step.is_multiple_of(setup.config.vlm_every.max(1))
        {
            // The simulated VLM's answer comes from what a camera could see of this stage now.
            let shown = setup.backends.vlm.shown();
            let truth = if shown.camera_truth {
                self.world.scorer.vlm_truth(&stage.name)
            } else {
                VlmTruth::Unknown
            };
            let frames = if shown.frames {
                if let Some(png) = self.world.env.frame_png() {
                    traffic.frames.push_back(png);
                }
                while traffic.frames.len() > 5 {
                    traffic.frames.pop_front();
                }
                traffic.frames.iter().cloned().collect()
            } else {
                Vec::new()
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
        // A handle on s_t, not a copy: the active stage is read from it while the slot changes.
        let current = self.steering.memory().cloned();
        let Some((current, stage)) = current
            .as_ref()
            .and_then(|m| Some((m, m.plan.get(m.active as usize)?)))
        else {
            self.push(record);
            return;
        };
        if self.stage_choice == StageChoice::Memoryless {
            // No memory to switch: the next step's stage is chosen afresh from what this step
            // left in view.
            let rows = std::mem::take(&mut self.proprio);
            let evidence = self.memoryless_evidence(&record.observation, rows);
            if let Err(e) = self.steering.switch_memoryless(&mut record, &evidence) {
                self.fail(&e);
            }
            self.executed_chunk = None;
            self.push(record);
            return;
        }
        let due = self.steering.due();
        let (answers, verdict, asked) = self.vlm_traffic(current.active, stage, due, setup);
        let evidence = due.then(|| Evidence {
            step: record.arena_step,
            proprio: std::mem::take(&mut self.proprio),
            chunks: self.executed_chunk.take().into_iter().collect(),
            keypoints: record.observation.keypoints.clone(),
            vlm: verdict,
        });
        // The oracle judge reads the scorer's truth after this step's execution.
        let truth = match setup.config.judge {
            StageJudge::Oracle => Some((self.world.truth(), self.world.truth_now())),
            StageJudge::Pace => None,
        };
        let switched = self.steering.switch(
            &mut record,
            evidence,
            Traffic { asked, answers },
            truth
                .as_ref()
                .map(|(stages, now)| OracleTruth { stages, now }),
        );
        if let Err(e) = switched {
            self.fail(&e);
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
            } else if self.steering.plan_done() {
                self.ledger.ended = Some("plan done");
            } else if self.world.env.step_limit_reached() {
                self.ledger.ended = Some("step limit");
            }
        }
        self.steering.advance();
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
        let (fuel_peak, memory_peak) = self.steering.peaks();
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
            control_steps: self.steering.control_step(),
            arena_steps: self.world.env.step_index(),
            ended: ended.into(),
            failure: self.ledger.failure.clone(),
            transitions: self.steering.take_transitions(),
            fuel_peak,
            episode_fuel: self.steering.program().map_or(0, |p| p.episode_use().fuel),
            memory_peak,
            held_chunks: self.ledger.held_chunks,
            clamped_chunks: self.ledger.clamped_chunks,
            digest,
        };
        let steps = std::mem::take(&mut self.ledger.steps);
        self.steering.release();
        self.traffic.vlm = None;
        Some(Finished {
            meta: self.ledger.meta.clone(),
            steps,
            outcome,
        })
    }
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
