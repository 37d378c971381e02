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
//! Both halves are the [`Steering`] core's, the same the arena's batched worker drives; a served
//! episode is only the driver: it samples its one chunk, sends the rows and waits for the state
//! they led to.
//!
//! Nothing of a scorer exists here: a served episode knows what the client sent and what the
//! program made of it, nothing else. Its step records (for a trace) carry no truth.

use std::sync::Arc;

use hymes_policy::{
    ActionAdapter, AdaptiveSchedule, GuidanceOptions, GuidedSampler, MotorPolicy,
    PolicyObservation, PolicySpec, SafetyEnvelope, SampleError, Verdict,
};
use hymes_runtime::types::{self as wit, Evidence, Memory, Observation};
use hymes_runtime::{Program, ProgramError};

use crate::config::LoopConfig;
use crate::pace::PaceConfig;
use crate::record::StepRecord;
use crate::steering::{
    After, Rules, Sampled, Steering, StepChunk, StepError, Traffic, held, sample_guided,
};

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
    pub prompt: crate::config::Prompt,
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
    /// The velocity server behind a remote policy failed (closed, timed out, answered an
    /// error): the episode ends; the policy reconnects on its next call.
    #[error("the policy server failed: {0}")]
    PolicyServer(String),
}

impl ServedError {
    fn program(e: &ProgramError) -> Self {
        ServedError::Program {
            kind: e.kind().to_string(),
            message: e.to_string(),
        }
    }
}

impl From<StepError> for ServedError {
    fn from(e: StepError) -> Self {
        match e {
            StepError::Program(e) => ServedError::program(&e),
            StepError::Ground(e) => ServedError::Ground(e.to_string()),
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
    /// The rows as sampled and as sent.
    chunk: StepChunk,
    /// The rows sent, as the evidence's chunk.
    sent: wit::Chunk,
}

/// One episode of a session: the [`Steering`] core over its program instance (which holds its
/// memory), and the step the last reply opened.
pub struct ServedEpisode {
    steering: Steering,
    initial_memory: Arc<Memory>,
    first_observation: Observation,
    sampler: GuidedSampler,
    /// Rows of each chunk a reply carries (clamped to 1..=horizon).
    rows: usize,
    /// The step the last reply opened.
    open: Option<Open>,
    /// o_t: what the program saw last.
    observation: Observation,
}

impl std::fmt::Debug for ServedEpisode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ServedEpisode")
            .field("instruction", &self.instruction())
            .field("control_step", &self.control_step())
            .field("active", &self.memory().active)
            .finish_non_exhaustive()
    }
}

impl ServedEpisode {
    /// s_1 = Init(l, o_1) in `program` (a fresh instance), for a policy of `spec`; `seed` starts
    /// the noise stream. Without a program the episode is the baseline: the policy samples
    /// alone, nothing steers, the memory stays empty.
    pub fn start(
        program: Option<Program>,
        instruction: &str,
        first: Observation,
        spec: &PolicySpec,
        seed: u64,
        config: ServedConfig,
    ) -> Result<ServedEpisode, ServedError> {
        let mut steering = Steering::new(
            program,
            instruction,
            seed,
            Rules {
                pace: config.pace,
                schedule: config.schedule,
                options: config.options,
                prompt: config.prompt,
            },
        );
        // Init returns no memory only without a program: the baseline's memory is empty.
        let initial_memory = steering
            .init(&first)
            .map_err(|e| ServedError::program(&e))?
            .unwrap_or_else(|| {
                Arc::new(Memory {
                    plan: Vec::new(),
                    active: 0,
                    bindings: Vec::new(),
                    counters: Vec::new(),
                    latches: Vec::new(),
                })
            });
        Ok(ServedEpisode {
            steering,
            initial_memory,
            first_observation: first.clone(),
            sampler: GuidedSampler::new(spec.steps, spec.convention),
            rows: config.rows,
            open: None,
            observation: first,
        })
    }

    pub fn instruction(&self) -> &str {
        self.steering.instruction()
    }

    /// The instruction the policy gets now: the client's prompt, or under
    /// [`Prompt::Stage`](crate::Prompt::Stage) the active stage's sub-instruction when the
    /// program gives one.
    pub fn policy_instruction(&self) -> &str {
        self.steering.policy_instruction()
    }

    /// The memory now.
    pub fn memory(&self) -> &Arc<Memory> {
        // The core holds a memory from a successful init (`start`) to the end of the episode.
        self.steering.memory().unwrap_or(&self.initial_memory)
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
        self.steering.control_step()
    }

    /// Stage transitions so far: (control step, stage left).
    pub fn transitions(&self) -> &[(u32, String)] {
        self.steering.transitions()
    }

    /// Fuel of all the episode's program calls.
    pub fn episode_fuel(&self) -> u64 {
        self.steering.program().map_or(0, |p| p.episode_use().fuel)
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
        let rows = self.rows.clamp(1, spec.horizon.max(1));
        let plan_done = self.steering.plan_done();
        let sampled = if plan_done {
            self.steering.coast();
            Sampled {
                chunk: held(hold, spec.horizon, dim),
                value: None,
                lambda: None,
            }
        } else {
            self.steering.select(&self.observation)?;
            self.sample(policy, &spec, shown, adapter, hold)?
        };
        let chunk = self.steering.envelope(sampled, rows, dim, envelope, hold);
        let sent_rows = chunk.executed.len() / dim.max(1);
        let step = ServedStep {
            actions: chunk.executed.clone(),
            rows: sent_rows,
            verdict: chunk.verdict.clone(),
            value: chunk.value,
            lambda: chunk.lambda,
            event,
            memory: Arc::clone(self.memory()),
            plan_done,
        };
        self.open = Some(Open {
            sent: wit::Chunk {
                horizon: sent_rows as u32,
                dim: dim as u32,
                values: chunk.executed.iter().map(|v| *v as f32).collect(),
            },
            chunk,
        });
        Ok((step, closed))
    }

    /// Closes the open step with the state that came back: PACE evidence when a query is due,
    /// verify -> vote -> update. Returns the closed step's record and e_t.
    fn close(
        &mut self,
        observation: &Observation,
    ) -> Result<(Option<StepRecord>, bool), ServedError> {
        let Some(Open { chunk, sent }) = self.open.take() else {
            return Ok((None, false));
        };
        let p = &observation.proprio;
        let mut record = self.steering.record(
            chunk,
            After {
                arena_step: observation.step,
                time_s: observation.time_s,
                joints: p.joints_rad.clone(),
                ee_position: [p.ee_position.x, p.ee_position.y, p.ee_position.z],
                gripper: p.gripper,
                observation: observation.clone(),
                frame: None,
            },
        );
        let evidence = self.steering.due().then(|| Evidence {
            step: observation.step,
            proprio: vec![observation.proprio.clone()],
            chunks: vec![sent],
            keypoints: observation.keypoints.clone(),
            vlm: None,
        });
        let switched = self
            .steering
            .switch(&mut record, evidence, Traffic::default(), None);
        self.steering.advance();
        switched.map_err(|e| ServedError::program(&e))?;
        let event = record.event;
        Ok((Some(record), event))
    }

    /// One guided chunk, denormalised, the policy's action columns only.
    fn sample(
        &mut self,
        policy: &mut dyn MotorPolicy,
        spec: &PolicySpec,
        shown: PolicyObservation<'_>,
        adapter: &ActionAdapter,
        hold: &[f64],
    ) -> Result<Sampled, ServedError> {
        let failed = |e: hymes_policy::FieldError| match e {
            hymes_policy::FieldError::Remote(m) => ServedError::PolicyServer(m),
            e => ServedError::Policy(e.to_string()),
        };
        let context = policy.condition(&[shown]).map_err(failed)?;
        let mut guide = self.steering.guide(hold, adapter, spec);
        let lambda = guide.lambda;
        let sampled = sample_guided(
            &mut self.sampler,
            policy,
            spec,
            &context,
            vec![Some(&mut guide)],
        );
        if let Some(e) = guide.failure() {
            return Err(ServedError::program(&e));
        }
        let mut samples = sampled.map_err(|e| match e {
            SampleError::Field(f) => failed(f),
            e => ServedError::Policy(e.to_string()),
        })?;
        let sample = samples
            .pop()
            .ok_or_else(|| ServedError::Policy("the sampler returned no chunk".into()))?;
        Ok(Sampled::new(spec, sample, lambda))
    }
}
