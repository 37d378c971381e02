//! An episode driven from outside: the client executes the rows, hymes serves them
//! (`hymes serve`, crate hymes-serve).
//!
//! The loop's own episodes ([`run`](crate::run())) drive an [`Environment`](crate::Environment):
//! they execute each row and read the robot back. A served episode is the same control step
//! turned around: a client (openpi's LIBERO runtime, a robot's own process) sends an
//! observation, gets rows back, executes them, and its next observation is the state those rows
//! led to. So each request first closes the step before it (PACE evidence from the state that
//! came back and the rows that were sent -> verify -> k-of-w vote -> update, the
//! [`stage_switch`](crate::stage_switch) the loop and replay use), then opens the next one
//! (select -> ground -> eq. 9's lambda -> guided sampling -> safety envelope -> the rows sent).
//!
//! Nothing of a scorer exists here: a served episode knows what the client sent and what the
//! program made of it, nothing else. Its step records (for a trace) carry no truth.

use std::sync::Arc;

use hymes_policy::constraint as native;
use hymes_policy::{
    ActionAdapter, AdaptiveSchedule, Episode as SamplerEpisode, FieldError, Guidance,
    GuidanceOptions, GuidedSampler, MotorPolicy, Objective, PolicyObservation, PolicySpec,
    RewardProvider, Rng, SafetyEnvelope, SampleError, ScheduleState, Verdict,
};
use hymes_runtime::types::{self as wit, Constraint, Evidence, Memory, Observation};
use hymes_runtime::{Program, ProgramError};

use crate::program_reward::ProgramReward;
use crate::record::{QueryRecord, StepRecord};
use crate::stage_switch::{SwitchError, evidence_for, stage_switch};
use crate::{LoopConfig, Pace, PaceConfig};

/// What shapes a served episode: the loop's PACE, schedule and guidance options, and how many
/// rows of each chunk a reply carries.
#[derive(Debug, Clone, PartialEq)]
pub struct ServedConfig {
    pub pace: PaceConfig,
    pub schedule: AdaptiveSchedule,
    pub options: GuidanceOptions,
    /// Rows of each sampled chunk sent to the client (clamped to 1..=horizon): what the client
    /// is taken to execute before its next request.
    pub rows: usize,
    /// What the policy is told: the client's prompt (the task instruction: the paper's
    /// protocol, the default) or the active stage's sub-instruction.
    pub prompt: crate::Prompt,
}

impl Default for ServedConfig {
    fn default() -> Self {
        let loop_config = LoopConfig::default();
        ServedConfig {
            pace: loop_config.pace,
            schedule: loop_config.schedule,
            options: loop_config.options,
            rows: loop_config.execute_steps,
            prompt: loop_config.prompt,
        }
    }
}

/// Why a served episode cannot go on. The session that holds it ends with the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServedError {
    #[error("the program failed ({kind}): {message}")]
    Program { kind: String, message: String },
    #[error("the program's constraint cannot be grounded: {0}")]
    Ground(String),
    #[error("the policy failed: {0}")]
    Policy(String),
}

impl ServedError {
    fn program(e: &ProgramError) -> Self {
        ServedError::Program {
            kind: e.kind().to_string(),
            message: e.to_string(),
        }
    }
}

/// What one request's step did.
#[derive(Debug, Clone)]
pub struct ServedStep {
    /// The rows to send, `rows` x the policy's action dimension, after the safety envelope.
    pub actions: Vec<f64>,
    pub rows: usize,
    /// What the envelope did to the sampled rows.
    pub verdict: Verdict,
    /// R on the sampled chunk and the lambda it was steered with (None when nothing steered).
    pub value: Option<f64>,
    pub lambda: Option<f64>,
    /// e_t of the step this request closed.
    pub event: bool,
    /// The memory after this request's update: what the next select sees.
    pub memory: Arc<Memory>,
    /// The plan is done: the rows hold the arm and nothing steers any more.
    pub plan_done: bool,
}

/// The step a reply opened, closed by the next request.
struct Open {
    record: StepRecord,
    /// The rows sent, as the evidence's chunk.
    chunk: wit::Chunk,
}

/// One episode of a session: its program instance (which holds its memory), PACE's vote, the
/// noise stream and eq. 9's schedule state.
pub struct ServedEpisode {
    program: Program,
    instruction: String,
    memory: Arc<Memory>,
    initial_memory: Arc<Memory>,
    first_observation: Observation,
    pace: Pace,
    noise: Rng,
    schedule_state: ScheduleState,
    residual: f64,
    residual_stage: Option<u32>,
    constraint: Option<Arc<Constraint>>,
    sampler: GuidedSampler,
    config: ServedConfig,
    /// The step the last reply opened.
    open: Option<Open>,
    /// o_t: what the program saw last.
    observation: Observation,
    control_step: u32,
    transitions: Vec<(u32, String)>,
}

impl std::fmt::Debug for ServedEpisode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServedEpisode")
            .field("instruction", &self.instruction)
            .field("control_step", &self.control_step)
            .field("active", &self.memory.active)
            .finish_non_exhaustive()
    }
}

impl ServedEpisode {
    /// s_1 = Init(l, o_1) in `program` (a fresh instance), for a policy of `spec`; `seed` starts
    /// the noise stream.
    pub fn start(
        mut program: Program,
        instruction: &str,
        first: Observation,
        spec: &PolicySpec,
        seed: u64,
        config: ServedConfig,
    ) -> Result<ServedEpisode, ServedError> {
        let memory = Arc::new(
            program
                .init(instruction, &first)
                .map_err(|e| ServedError::program(&e))?
                .clone(),
        );
        Ok(ServedEpisode {
            program,
            instruction: instruction.to_string(),
            initial_memory: Arc::clone(&memory),
            memory,
            first_observation: first.clone(),
            pace: Pace::new(config.pace.clone()),
            noise: Rng::new(seed),
            schedule_state: ScheduleState::default(),
            residual: 0.0,
            residual_stage: None,
            constraint: None,
            sampler: GuidedSampler::new(spec.steps, spec.convention),
            config,
            open: None,
            observation: first,
            control_step: 0,
            transitions: Vec::new(),
        })
    }

    pub fn instruction(&self) -> &str {
        &self.instruction
    }

    /// The instruction the policy gets now: the client's prompt, or under
    /// [`Prompt::Stage`](crate::Prompt::Stage) the active stage's sub-instruction when the
    /// program gives one.
    pub fn policy_instruction(&self) -> &str {
        self.config
            .prompt
            .words(Some(&self.memory), &self.instruction)
    }

    /// The memory now.
    pub fn memory(&self) -> &Arc<Memory> {
        &self.memory
    }

    /// s_1, as init returned it.
    pub fn initial_memory(&self) -> &Arc<Memory> {
        &self.initial_memory
    }

    /// o_1, as the program saw it at init.
    pub fn first_observation(&self) -> &Observation {
        &self.first_observation
    }

    /// Requests served so far.
    pub fn control_step(&self) -> u32 {
        self.control_step
    }

    /// Stage transitions so far: (control step, stage left).
    pub fn transitions(&self) -> &[(u32, String)] {
        &self.transitions
    }

    /// The program instance (its cost counters).
    pub fn program(&self) -> &Program {
        &self.program
    }

    /// One request: `observation` is the state the rows sent last led to (o_{t+1}), `shown` what
    /// the policy sees of it. Closes the step before (returned as its record) and opens the next
    /// (the rows to send). `adapter` maps this request's chunk to the end effector (an ee-delta
    /// space starts where the end effector is now), `hold` is the action row that holds the arm
    /// now (what the envelope falls back to).
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        observation: Observation,
        shown: PolicyObservation<'_>,
        policy: &mut dyn MotorPolicy,
        adapter: &ActionAdapter,
        envelope: &SafetyEnvelope,
        hold: &[f64],
    ) -> Result<(ServedStep, Option<StepRecord>), ServedError> {
        let (closed, event) = self.close(&observation)?;
        self.observation = observation;
        let spec = policy.spec().clone();
        let dim = spec.action_dim;
        let rows = self.config.rows.clamp(1, spec.horizon.max(1));
        let plan_done = self.memory.active as usize >= self.memory.plan.len();
        let held =
            |rows: usize| -> Vec<f64> { hold.iter().copied().cycle().take(rows * dim).collect() };
        let (sampled, value, lambda) = if plan_done {
            self.constraint = None;
            (held(spec.horizon), None, None)
        } else {
            let grounded = self.select()?;
            let lambda = grounded
                .as_ref()
                .and_then(|c| self.lambda(c, adapter, &spec, hold));
            let (chunk, value) = self.sample(policy, &spec, shown, adapter, grounded, lambda)?;
            (chunk, value, lambda)
        };
        let head: Vec<f64> = sampled.iter().copied().take(rows * dim).collect();
        let enveloped = envelope.apply(hold, &head);
        let envelope_note = match &enveloped.verdict {
            Verdict::Passed => "passed".to_string(),
            Verdict::Clamped { changed } => format!("clamped {changed}"),
            Verdict::Held { reason } => format!("held: {reason}"),
        };
        if let Some(v) = value {
            self.residual = -v;
        }
        let sent_rows = enveloped.chunk.len() / dim.max(1);
        let proprio = &self.observation.proprio;
        self.open = Some(Open {
            chunk: wit::Chunk {
                horizon: sent_rows as u32,
                dim: dim as u32,
                values: enveloped.chunk.iter().map(|v| *v as f32).collect(),
            },
            record: StepRecord {
                control_step: self.control_step,
                arena_step: self.observation.step,
                time_s: self.observation.time_s,
                executed: enveloped.chunk.clone(),
                sampled,
                envelope: envelope_note,
                joints: proprio.joints_rad.clone(),
                ee_position: [
                    proprio.ee_position.x,
                    proprio.ee_position.y,
                    proprio.ee_position.z,
                ],
                gripper: proprio.gripper,
                memory: Some(Arc::clone(&self.memory)),
                constraint: self.constraint.clone(),
                constraint_value: value,
                lambda,
                query: None,
                event: false,
                memory_after: None,
                observation: self.observation.clone(),
                truth: Vec::new(),
                truth_now: Vec::new(),
                oracle: None,
                frame: None,
            },
        });
        Ok((
            ServedStep {
                actions: enveloped.chunk,
                rows: sent_rows,
                verdict: enveloped.verdict,
                value,
                lambda,
                event,
                memory: Arc::clone(&self.memory),
                plan_done,
            },
            closed,
        ))
    }

    /// Closes the open step with the state that came back: PACE evidence when a query is due,
    /// verify -> vote -> update. Returns the closed step's record and e_t.
    fn close(
        &mut self,
        observation: &Observation,
    ) -> Result<(Option<StepRecord>, bool), ServedError> {
        let Some(Open { mut record, chunk }) = self.open.take() else {
            return Ok((None, false));
        };
        let step = self.control_step;
        self.control_step += 1;
        let p = &observation.proprio;
        record.arena_step = observation.step;
        record.time_s = observation.time_s;
        record.joints = p.joints_rad.clone();
        record.ee_position = [p.ee_position.x, p.ee_position.y, p.ee_position.z];
        record.gripper = p.gripper;
        record.observation = observation.clone();
        let current = Arc::clone(&self.memory);
        let Some(stage) = current.plan.get(current.active as usize) else {
            return Ok((Some(record), false));
        };
        let evidence = self.pace.due(step).then(|| {
            evidence_for(
                stage,
                Evidence {
                    step: observation.step,
                    proprio: vec![observation.proprio.clone()],
                    chunks: vec![chunk],
                    keypoints: observation.keypoints.clone(),
                    vlm: None,
                },
            )
        });
        let switched = stage_switch(
            &mut self.program,
            &current,
            &mut self.pace,
            stage,
            evidence.as_ref(),
            observation,
            None,
        );
        let query_record = |query: Option<crate::stage_switch::Query>| {
            query
                .zip(evidence.clone())
                .map(|(q, evidence)| QueryRecord {
                    evidence,
                    judgment: q.judgment,
                    vlm_asked: None,
                    vlm_answers: Vec::new(),
                    decision: q.decision,
                })
        };
        match switched {
            Ok(s) => {
                if s.next.active != current.active {
                    self.transitions.push((step, stage.name.clone()));
                }
                record.query = query_record(s.query);
                record.event = s.event;
                self.memory = Arc::clone(&s.next);
                record.memory_after = Some(s.next);
                Ok((Some(record), s.event))
            }
            Err(SwitchError::Verify(e)) => Err(ServedError::program(&e)),
            Err(SwitchError::Update { error, .. }) => Err(ServedError::program(&error)),
        }
    }

    /// R_t = C(s_t, o_t, l), grounded on o_t's keypoints (None: nothing steers).
    fn select(&mut self) -> Result<Option<native::Constraint>, ServedError> {
        let previous = self.constraint.take();
        let selected = self
            .program
            .select(&self.observation, &self.instruction)
            .map_err(|e| ServedError::program(&e))?;
        let grounded = crate::ground(&selected, &self.observation.keypoints)
            .map_err(|e| ServedError::Ground(e.to_string()))?;
        self.constraint = Some(match previous {
            Some(p) if *p == selected => p,
            _ => Arc::new(selected),
        });
        Ok(Some(grounded).filter(|c| !c.terms.is_empty() || c.custom.is_some()))
    }

    /// Eq. 9's lambda, measuring the residual at the held arm when a stage starts.
    fn lambda(
        &mut self,
        constraint: &native::Constraint,
        adapter: &ActionAdapter,
        spec: &PolicySpec,
        hold: &[f64],
    ) -> Option<f64> {
        let stage = self.memory.active;
        if self.residual_stage != Some(stage) {
            self.residual =
                crate::episode::residual_at_hold(constraint, adapter, spec, &spec.widen(hold));
            self.residual_stage = Some(stage);
        }
        Some(
            self.schedule_state
                .lambda(&self.config.schedule, stage, self.residual),
        )
    }

    /// One guided chunk, denormalised, the policy's action columns only.
    fn sample(
        &mut self,
        policy: &mut dyn MotorPolicy,
        spec: &PolicySpec,
        shown: PolicyObservation<'_>,
        adapter: &ActionAdapter,
        constraint: Option<native::Constraint>,
        lambda: Option<f64>,
    ) -> Result<(Vec<f64>, Option<f64>), ServedError> {
        let failed = |e: FieldError| ServedError::Policy(e.to_string());
        let context = policy.condition(&[shown]).map_err(failed)?;
        let noise = self.noise.normals(spec.horizon * spec.field_dim);
        let custom = constraint.as_ref().is_some_and(|c| c.custom.is_some());
        let mut reward = custom.then(|| ProgramReward::new(&mut self.program));
        let guidance = match (&constraint, lambda) {
            (Some(c), Some(lambda)) => Some(Guidance {
                objective: Objective {
                    constraint: c,
                    adapter,
                    normalization: &spec.normalization,
                },
                lambda,
                options: self.config.options,
            }),
            _ => None,
        };
        let mut episodes = [SamplerEpisode {
            context: &context,
            noise: &noise,
            guidance,
            provider: reward.as_mut().map(|p| p as &mut dyn RewardProvider),
        }];
        let sampled = self.sampler.sample(policy, &mut episodes);
        if let Some(e) = reward.and_then(|r| r.failed) {
            return Err(ServedError::program(&e));
        }
        let mut samples = sampled.map_err(|e| match e {
            SampleError::Field(f) => failed(f),
            e => ServedError::Policy(e.to_string()),
        })?;
        let sample = samples
            .pop()
            .ok_or_else(|| ServedError::Policy("the sampler returned no chunk".into()))?;
        Ok((
            spec.actions_of(&spec.normalization.denormalize(&sample.chunk)),
            sample.reward,
        ))
    }
}
