//! The episode loop of paper eqs. 3-6 on the built-in arena.
//!
//! Per control step: select (C) -> ground -> guided sampling (eq. 8, eq. 9's schedule) -> safety
//! envelope -> execute the first rows -> PACE evidence -> verify (V) -> k-of-w vote -> update (U).
//! A program error ends that episode as a failure with its reason (the arm holds where it is);
//! the run goes on.
//!
//! Episodes run in lockstep batches on worker threads: each worker owns a policy session and
//! samples the chunks of its whole batch with one batched velocity call per Euler step. A batch is
//! a pure function of the jobs (same task, seeds in the same block of [`LoopConfig::batch`]), and
//! every episode has its own arena, noise stream, VLM, PACE vote and program instance, so an
//! episode's result does not depend on thread count, scheduling or which other jobs ran.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;

use hymes_arena::{Arena, Expert, Task};
use hymes_env::VlmTruth;
use hymes_policy::constraint as native;
use hymes_policy::{
    ActionAdapter, AdaptiveSchedule, Episode, Guidance, GuidanceOptions, GuidedSampler,
    Normalization, Objective, Policy, Rng, SafetyEnvelope, ScheduleState, Verdict, so101_adapter,
};
use hymes_runtime::types::{self as wit, Constraint, Evidence, Memory, Observation};
use hymes_runtime::{Program, ProgramError};
use sha2::{Digest, Sha256};

use crate::record::{
    EpisodeMeta, EpisodeOutcome, Failure, LoopSettings, Mode, QueryRecord, StepRecord,
};
use crate::vlm::{Vlm, VlmQuery};
use crate::{OpenAiConfig, OpenAiVlm, Pace, PaceConfig, PaceEvidence, SimulatedVlm, VlmErrorModel};

/// One episode to run.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    /// Position in the run (reports and traces are ordered by it).
    pub index: u32,
    pub task: Task,
    pub seed: u64,
}

/// The jobs of `tasks` with seeds `first_seed..first_seed + episodes` each (the task's own
/// protocol count when `episodes` is None), indexed in order.
pub fn jobs(tasks: &[Task], episodes: Option<u32>, first_seed: u64) -> Vec<Job> {
    let mut out = Vec::new();
    for task in tasks {
        for k in 0..episodes.unwrap_or(task.episodes) {
            out.push(Job {
                index: out.len() as u32,
                task: task.clone(),
                seed: first_seed + u64::from(k),
            });
        }
    }
    out
}

/// Who moves the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Actor {
    /// The flow-matching policy, steered by the program's constraint in [`Mode::Hymes`].
    Policy,
    /// The arena's scripted expert (the program still selects, verifies and updates, unapplied):
    /// for testing programs against a competent arm.
    Expert,
}

/// Where VLM verdicts come from.
#[derive(Debug, Clone, PartialEq)]
pub enum VlmBackend {
    /// The arena's ground truth through an error model.
    Simulated(VlmErrorModel),
    /// An OpenAI-compatible chat-completions server (frames are rendered for it).
    OpenAi(OpenAiConfig),
    /// No VLM: PACE runs on proprioception alone.
    None,
}

/// Everything that shapes a run besides the jobs.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopConfig {
    /// Arena steps executed from each sampled chunk.
    pub execute_steps: usize,
    /// Eq. 9's schedule of the guidance scale.
    pub schedule: AdaptiveSchedule,
    pub options: GuidanceOptions,
    pub pace: PaceConfig,
    /// A VLM question every this many control steps while the stage has one.
    pub vlm_every: u32,
    pub vlm: VlmBackend,
    /// Gaussian noise on the program's keypoints, metres.
    pub keypoint_noise_m: f64,
    /// Episodes sampled together on one worker.
    pub batch: usize,
    /// Worker threads; 0 = one per core.
    pub workers: usize,
    /// Keep every step record (for a trace); otherwise only outcomes are kept.
    pub record_steps: bool,
    /// Render a PNG frame into the step record every this many control steps (when recording).
    pub frame_every: Option<u32>,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            execute_steps: 4,
            // Measured on the arena policy (host/policy/tests/arena_policy.rs): full strength at
            // stage entry, halved at 40 % of the residual removed, gone near the target.
            schedule: AdaptiveSchedule {
                lambda0: 700.0,
                beta: 15.0,
                p_mid: 0.4,
            },
            options: GuidanceOptions::default(),
            pace: PaceConfig::default(),
            vlm_every: 2,
            vlm: VlmBackend::Simulated(VlmErrorModel::default()),
            keypoint_noise_m: 0.0,
            batch: 8,
            workers: 0,
            record_steps: false,
            frame_every: None,
        }
    }
}

impl LoopConfig {
    /// The settings a trace header records.
    pub fn settings(&self) -> LoopSettings {
        LoopSettings {
            execute_steps: self.execute_steps,
            lambda0: self.schedule.lambda0,
            beta: self.schedule.beta,
            p_mid: self.schedule.p_mid,
            pace: self.pace.clone(),
            vlm_every: self.vlm_every,
            vlm: match &self.vlm {
                VlmBackend::Simulated(m) => *m,
                _ => VlmErrorModel {
                    false_positive: f64::NAN,
                    false_negative: f64::NAN,
                    latency_steps: 0,
                    ..VlmErrorModel::default()
                },
            },
            keypoint_noise_m: self.keypoint_noise_m,
        }
    }
}

/// A finished episode, as the workers hand it to the caller.
#[derive(Debug, Clone, PartialEq)]
pub struct Finished {
    pub meta: EpisodeMeta,
    /// Every control step, when [`LoopConfig::record_steps`]; else empty.
    pub steps: Vec<StepRecord>,
    pub outcome: EpisodeOutcome,
}

/// Why a run could not run (an episode's own failure is in its outcome instead).
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    #[error("cannot load the policy from {dir}: {message}")]
    Policy { dir: PathBuf, message: String },
    #[error("the policy's action space is not the SO-101's six joint positions (dim {dim})")]
    ActionSpace { dim: usize },
    #[error("HyMeS mode needs a program")]
    NoProgram,
    #[error("policy inference failed: {0}")]
    Sampling(String),
}

/// What a run needs besides its jobs.
#[derive(Debug, Clone, Copy)]
pub struct RunSetup<'a> {
    pub policy_dir: &'a Path,
    /// The loaded program (each episode runs in its own fresh instance of it).
    pub program: Option<&'a Program>,
    pub mode: Mode,
    pub actor: Actor,
    pub config: &'a LoopConfig,
}

/// Runs `jobs`, calling `on_finished` on the caller's thread as each episode ends (in completion
/// order), and returns the outcomes in job order.
pub fn run(
    setup: RunSetup<'_>,
    jobs: &[Job],
    mut on_finished: impl FnMut(&Finished),
) -> Result<Vec<EpisodeOutcome>, LoopError> {
    if setup.mode == Mode::Hymes && setup.program.is_none() {
        return Err(LoopError::NoProgram);
    }
    let blocks = blocks(jobs, setup.config.batch.max(1));
    let workers = match setup.config.workers {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    }
    .clamp(1, blocks.len().max(1));
    // Instances are made on the caller's thread (a Program is Send, not Sync).
    let program = setup.program.map(|p| Mutex::new(p.instance()));
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel::<Result<Finished, LoopError>>();
    let mut outcomes: Vec<Option<EpisodeOutcome>> = vec![None; jobs.len()];
    let mut error = None;
    std::thread::scope(|scope| {
        for _ in 0..workers {
            let tx = tx.clone();
            let (blocks, next, program) = (&blocks, &next, &program);
            scope.spawn(move || {
                let mut worker = match Worker::new(setup) {
                    Ok(w) => w,
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        return;
                    }
                };
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(block) = blocks.get(i) else { break };
                    let instances: Vec<Option<Program>> = block
                        .iter()
                        .map(|_| {
                            program.as_ref().map(|p| {
                                p.lock()
                                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                                    .instance()
                            })
                        })
                        .collect();
                    let result = worker.run_block(block, instances, &tx);
                    if let Err(e) = result {
                        let _ = tx.send(Err(e));
                        break;
                    }
                }
            });
        }
        drop(tx);
        for message in rx {
            match message {
                Ok(finished) => {
                    if let Some(slot) = jobs
                        .iter()
                        .position(|j| j.index == finished.outcome.index)
                        .and_then(|p| outcomes.get_mut(p))
                    {
                        *slot = Some(finished.outcome.clone());
                    }
                    on_finished(&finished);
                }
                Err(e) => {
                    // Stop handing out blocks; workers finish the one they hold.
                    next.store(usize::MAX / 2, Ordering::Relaxed);
                    error.get_or_insert(e);
                }
            }
        }
    });
    if let Some(e) = error {
        return Err(e);
    }
    Ok(outcomes.into_iter().flatten().collect())
}

/// Jobs grouped into lockstep batches: the same task, seeds in the same block of `batch`.
fn blocks(jobs: &[Job], batch: usize) -> Vec<Vec<Job>> {
    let mut out: Vec<Vec<Job>> = Vec::new();
    for job in jobs {
        let key = |j: &Job| {
            (
                j.task.id.clone(),
                j.task.instruction.clone(),
                j.seed / batch as u64,
            )
        };
        match out.iter_mut().find(|b| key(&b[0]) == key(job)) {
            Some(b) => b.push(job.clone()),
            None => out.push(vec![job.clone()]),
        }
    }
    out
}

/// A worker thread's own policy session and sampler.
struct Worker<'a> {
    setup: RunSetup<'a>,
    policy: Option<Policy>,
    sampler: GuidedSampler,
    norm: Normalization,
    adapter: ActionAdapter,
    horizon: usize,
    dim: usize,
    envelope: SafetyEnvelope,
}

impl<'a> Worker<'a> {
    fn new(setup: RunSetup<'a>) -> Result<Worker<'a>, LoopError> {
        let policy = Policy::load(setup.policy_dir).map_err(|e| LoopError::Policy {
            dir: setup.policy_dir.to_path_buf(),
            message: e.to_string(),
        })?;
        let m = policy.manifest.clone();
        // The expert needs no policy session (nor ONNX Runtime) beyond the manifest check.
        let policy = (setup.actor == Actor::Policy).then_some(policy);
        if m.actions.dim != 6 {
            return Err(LoopError::ActionSpace { dim: m.actions.dim });
        }
        Ok(Worker {
            setup,
            sampler: GuidedSampler::new(m.sampling.steps, m.sampling.time_convention),
            norm: m.action_normalization(),
            adapter: so101_adapter(),
            horizon: m.actions.horizon,
            dim: m.actions.dim,
            envelope: SafetyEnvelope::so101(),
            policy,
        })
    }

    fn run_block(
        &mut self,
        block: &[Job],
        programs: Vec<Option<Program>>,
        tx: &mpsc::Sender<Result<Finished, LoopError>>,
    ) -> Result<(), LoopError> {
        let setup = self.setup;
        let mut slots: Vec<Slot> = block
            .iter()
            .zip(programs)
            .map(|(job, program)| Slot::start(job, program, setup))
            .collect();
        loop {
            let active: Vec<usize> = (0..slots.len()).filter(|i| slots[*i].live()).collect();
            if active.is_empty() {
                // Episodes that ended before any step (every init in the block failed).
                for slot in &mut slots {
                    if let Some(finished) = slot.finish_if_done(setup) {
                        let _ = tx.send(Ok(finished));
                    }
                }
                break;
            }
            // C: each episode's constraint, grounded.
            for &i in &active {
                slots[i].select(setup.mode);
            }
            let active: Vec<usize> = active.into_iter().filter(|i| slots[*i].live()).collect();
            let chunks = match setup.actor {
                Actor::Policy => self.sample(&mut slots, &active)?,
                Actor::Expert => active.iter().map(|_| None).collect(),
            };
            for (&i, chunk) in active.iter().zip(chunks) {
                slots[i].execute(chunk, self.horizon, self.dim, &self.envelope, setup);
            }
            for &i in &active {
                slots[i].verify_and_update(setup);
            }
            // Every episode that ended this step, whichever call ended it.
            for slot in &mut slots {
                if let Some(finished) = slot.finish_if_done(setup) {
                    let _ = tx.send(Ok(finished));
                }
            }
        }
        Ok(())
    }

    /// One guided chunk per active episode, in one batched sampling call.
    fn sample(
        &mut self,
        slots: &mut [Slot],
        active: &[usize],
    ) -> Result<Vec<Option<Sampled>>, LoopError> {
        let Some(policy) = self.policy.as_mut() else {
            return Ok(active.iter().map(|_| None).collect());
        };
        // Every call has the same shape: `batch` rows, each episode in the row its seed gives
        // (seeds of a block are distinct mod batch), idle rows zero. ONNX Runtime's kernels pick
        // their path by batch size, so a varying batch would make an episode's numbers depend on
        // which others happen to run beside it.
        let rows = self.setup.config.batch.max(1);
        let row: Vec<usize> = active
            .iter()
            .map(|&i| (slots[i].job.seed % rows as u64) as usize)
            .collect();
        let mut row_episode: Vec<Option<usize>> = vec![None; rows];
        for (k, &r) in row.iter().enumerate() {
            match row_episode.get_mut(r) {
                Some(slot @ None) => *slot = Some(k),
                _ => {
                    return Err(LoopError::Sampling(format!(
                        "two episodes of one batch share row {r} (seeds must be distinct mod {rows})"
                    )));
                }
            }
        }
        let odim = policy.manifest.observation.dim;
        let mut obs = vec![0.0f64; rows * odim];
        for (&i, &r) in active.iter().zip(&row) {
            for (o, v) in obs[r * odim..(r + 1) * odim]
                .iter_mut()
                .zip(slots[i].arena.policy_observation())
            {
                *o = f64::from(v);
            }
        }
        let contexts = policy
            .encode(&obs)
            .map_err(|e| LoopError::Sampling(e.to_string()))?;
        let cdim = contexts.len() / rows;
        let n = self.horizon * self.dim;
        let mut noises: Vec<Vec<f32>> = vec![vec![0.0; n]; rows];
        for (&i, &r) in active.iter().zip(&row) {
            noises[r] = slots[i].noise.normals(n);
        }
        // Residual and lambda per steered episode.
        let mut lambdas = Vec::with_capacity(active.len());
        for &i in active {
            let s = &mut slots[i];
            let lambda = match (&s.native, s.stage_index()) {
                (Some(c), Some(stage)) if !c.terms.is_empty() => {
                    let objective = Objective {
                        constraint: c,
                        adapter: &self.adapter,
                        normalization: &self.norm,
                    };
                    if s.residual_stage != Some(stage) {
                        let held: Vec<f64> =
                            s.arena.joints().iter().copied().cycle().take(n).collect();
                        let value = objective
                            .value(&self.norm.normalize(&held), self.horizon, None)
                            .unwrap_or(0.0);
                        s.residual = -value;
                        s.residual_stage = Some(stage);
                    }
                    Some(
                        s.schedule_state
                            .lambda(&self.setup.config.schedule, stage, s.residual),
                    )
                }
                _ => None,
            };
            lambdas.push(lambda);
        }
        let mut episodes: Vec<Episode<'_>> = Vec::with_capacity(rows);
        for (r, episode) in row_episode.iter().enumerate() {
            let guidance = match episode.map(|k| (&slots[active[k]].native, lambdas[k])) {
                Some((Some(c), Some(lambda))) => Some(Guidance {
                    objective: Objective {
                        constraint: c,
                        adapter: &self.adapter,
                        normalization: &self.norm,
                    },
                    lambda,
                    options: self.setup.config.options,
                }),
                _ => None,
            };
            episodes.push(Episode {
                context: &contexts[r * cdim..(r + 1) * cdim],
                noise: &noises[r],
                guidance,
                provider: None,
            });
        }
        let mut samples = self
            .sampler
            .sample(policy, &mut episodes)
            .map_err(|e| LoopError::Sampling(e.to_string()))?;
        drop(episodes);
        let mut out = Vec::with_capacity(active.len());
        for (k, &r) in row.iter().enumerate() {
            let s = &mut samples[r];
            out.push(Some(Sampled {
                chunk: self.norm.denormalize(&s.chunk),
                value: s.reward.take(),
                lambda: lambdas[k],
            }));
        }
        Ok(out)
    }
}

/// A sampled chunk, denormalised, with R on it and the lambda it was steered with.
struct Sampled {
    chunk: Vec<f64>,
    value: Option<f64>,
    lambda: Option<f64>,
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

/// One episode in flight.
struct Slot {
    job: Job,
    arena: Arena,
    expert: Option<Expert>,
    /// The episode's program instance, which holds its memory s_t.
    program: Option<Program>,
    /// o_t: the program's view now.
    observation: Observation,
    meta: EpisodeMeta,
    pace: Pace,
    vlm: Option<Box<dyn Vlm>>,
    frames: VecDeque<Vec<u8>>,
    noise: Rng,
    schedule_state: ScheduleState,
    residual: f64,
    residual_stage: Option<u32>,
    /// R_t this step, as selected and as grounded.
    constraint: Option<Constraint>,
    native: Option<native::Constraint>,
    /// Filled by execute, read by verify_and_update.
    pending: Option<StepRecord>,
    proprio: Vec<wit::Proprio>,
    executed_chunk: Option<wit::Chunk>,
    control_step: u32,
    steps: Vec<StepRecord>,
    digest: Sha256,
    transitions: Vec<(u32, String)>,
    failure: Option<Failure>,
    ended: Option<&'static str>,
    reported: bool,
    record_steps: bool,
    fuel_peak: u64,
    memory_peak: usize,
    held_chunks: u32,
    clamped_chunks: u32,
}

impl Slot {
    fn start(job: &Job, program: Option<Program>, setup: RunSetup<'_>) -> Slot {
        let config = setup.config;
        let arena = Arena::new(&job.task, job.seed).with_keypoint_noise(config.keypoint_noise_m);
        let observation = crate::convert::observation(&arena.program_observation());
        let vlm: Option<Box<dyn Vlm>> = match (&config.vlm, setup.mode) {
            (_, Mode::Baseline) | (VlmBackend::None, _) => None,
            (VlmBackend::Simulated(m), _) => {
                Some(Box::new(SimulatedVlm::new(*m, stream_seed(job, "vlm"))))
            }
            (VlmBackend::OpenAi(c), _) => Some(Box::new(OpenAiVlm::new(c.clone()))),
        };
        let meta = EpisodeMeta {
            index: job.index,
            task: job.task.id.clone(),
            category: job.task.category.as_str().into(),
            instruction: job.task.instruction.clone(),
            seed: job.seed,
            mode: setup.mode,
            stages: arena.stages().iter().map(|s| s.name.clone()).collect(),
            first_observation: observation.clone(),
            initial_memory: None,
        };
        let mut slot = Slot {
            expert: (setup.actor == Actor::Expert).then(|| Expert::new(&arena)),
            job: job.clone(),
            arena,
            program: if setup.mode == Mode::Hymes {
                program
            } else {
                None
            },
            observation,
            meta,
            pace: Pace::new(config.pace.clone()),
            vlm,
            frames: VecDeque::new(),
            noise: Rng::new(stream_seed(job, "noise")),
            schedule_state: ScheduleState::default(),
            residual: 0.0,
            residual_stage: None,
            constraint: None,
            native: None,
            pending: None,
            proprio: Vec::new(),
            executed_chunk: None,
            control_step: 0,
            steps: Vec::new(),
            digest: Sha256::new(),
            transitions: Vec::new(),
            failure: None,
            ended: None,
            reported: false,
            record_steps: config.record_steps,
            fuel_peak: 0,
            memory_peak: 0,
            held_chunks: 0,
            clamped_chunks: 0,
        };
        if let Some(program) = slot.program.as_mut() {
            match program.init(&job.task.instruction, &slot.observation) {
                Ok(memory) => slot.meta.initial_memory = Some(memory.clone()),
                Err(e) => slot.fail(&e),
            }
            slot.note_cost();
        }
        slot
    }

    fn live(&self) -> bool {
        self.ended.is_none()
    }

    /// s_t, as the program holds it (none in the baseline, or when init failed).
    fn memory(&self) -> Option<&Memory> {
        self.program.as_ref()?.memory()
    }

    fn stage_index(&self) -> Option<u32> {
        self.memory().map(|m| m.active)
    }

    fn note_cost(&mut self) {
        if let Some(p) = &self.program {
            let last = p.last_call();
            self.fuel_peak = self.fuel_peak.max(last.fuel_used);
            self.memory_peak = self.memory_peak.max(last.memory_bytes);
        }
    }

    fn fail(&mut self, e: &ProgramError) {
        self.fail_with(e.kind(), e.to_string());
    }

    fn fail_with(&mut self, kind: &str, message: String) {
        self.failure = Some(Failure {
            control_step: self.control_step,
            kind: kind.into(),
            message,
        });
        // The arm holds its position: nothing more is executed.
        self.ended = Some("failure");
    }

    /// R_t = C(s_t, o_t, l), grounded on o_t's keypoints.
    fn select(&mut self, mode: Mode) {
        self.constraint = None;
        self.native = None;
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
                    self.native = Some(n);
                    self.constraint = Some(c);
                }
                Err(e) => self.fail_with("ground", e.to_string()),
            },
            Err(e) => self.fail(&e),
        }
    }

    /// Envelope, execute, observe.
    fn execute(
        &mut self,
        sampled: Option<Sampled>,
        horizon: usize,
        dim: usize,
        envelope: &SafetyEnvelope,
        setup: RunSetup<'_>,
    ) {
        let rows = setup.config.execute_steps.clamp(1, horizon.max(1));
        let current = self.arena.joints().to_vec();
        let (sampled_chunk, value, lambda, executed, verdict) = match (sampled, &mut self.expert) {
            (Some(s), _) => {
                let take = rows * dim;
                let head: Vec<f64> = s.chunk.iter().copied().take(take).collect();
                let enveloped = envelope.apply(&current, &head);
                (
                    s.chunk,
                    s.value,
                    s.lambda,
                    enveloped.chunk,
                    enveloped.verdict,
                )
            }
            (None, Some(expert)) => {
                let mut out = Vec::with_capacity(rows * dim);
                let mut probe = self.arena.clone();
                for _ in 0..rows {
                    let a = expert.act(&probe);
                    probe.step(&a);
                    out.extend_from_slice(&a);
                }
                (out.clone(), None, None, out, Verdict::Passed)
            }
            (None, None) => {
                let held: Vec<f64> = current.iter().copied().cycle().take(rows * dim).collect();
                (held.clone(), None, None, held, Verdict::Passed)
            }
        };
        let envelope_note = match &verdict {
            Verdict::Passed => "passed".to_string(),
            Verdict::Clamped { changed } => {
                self.clamped_chunks += 1;
                format!("clamped {changed}")
            }
            Verdict::Held { reason } => {
                self.held_chunks += 1;
                format!("held: {reason}")
            }
        };
        if let Some(v) = value {
            self.residual = -v;
        }
        self.proprio.clear();
        for row in executed.chunks(dim) {
            if self.arena.is_done() {
                break;
            }
            let mut a = [0.0; 6];
            a.copy_from_slice(&row[..6.min(row.len())]);
            self.arena.step(&a);
            self.proprio.push(crate::convert::proprio(
                &self.arena.program_observation().proprio,
            ));
        }
        self.executed_chunk = Some(wit::Chunk {
            horizon: (executed.len() / dim.max(1)) as u32,
            dim: dim as u32,
            values: executed.iter().map(|v| *v as f32).collect(),
        });
        let after = self.arena.program_observation();
        let observation = crate::convert::observation(&after);
        let frame = match setup.config.frame_every {
            Some(every)
                if setup.config.record_steps && self.control_step.is_multiple_of(every.max(1)) =>
            {
                self.arena.render().to_png().ok()
            }
            _ => None,
        };
        let joints = self.arena.joints().to_vec();
        self.pending = Some(StepRecord {
            control_step: self.control_step,
            arena_step: self.arena.step_index(),
            time_s: self.arena.time_s(),
            executed,
            sampled: sampled_chunk,
            envelope: envelope_note,
            joints,
            ee_position: after.proprio.ee_position_m,
            gripper: after.proprio.gripper,
            memory: self.memory().cloned(),
            constraint: self.constraint.clone(),
            constraint_value: value,
            lambda,
            query: None,
            event: false,
            memory_after: None,
            observation,
            truth: Vec::new(),
            frame,
        });
    }

    /// PACE evidence -> V -> vote -> U.
    fn verify_and_update(&mut self, setup: RunSetup<'_>) {
        let Some(mut record) = self.pending.take() else {
            return;
        };
        let step = self.control_step;
        let active = self
            .memory()
            .and_then(|m| Some((m.active, m.plan.get(m.active as usize)?.clone())));
        if let Some((active, stage)) = active
            && let Some(program) = self.program.as_mut()
        {
            // VLM traffic: answers that arrived, then a new question when one is due.
            let mut answers = Vec::new();
            let mut verdict = None;
            let mut asked = None;
            if let Some(vlm) = self.vlm.as_mut() {
                answers = vlm.poll(step);
                verdict = answers
                    .iter()
                    .rev()
                    .find(|a| {
                        a.stage == active && Some(&a.question) == stage.verify.question.as_ref()
                    })
                    .and_then(|a| {
                        a.done.map(|done| wit::VlmVerdict {
                            question: a.question.clone(),
                            done,
                            confidence: a.confidence,
                        })
                    });
                if let Some(question) = &stage.verify.question
                    && self.pace.due(step)
                    && step.is_multiple_of(setup.config.vlm_every.max(1))
                {
                    let truth = self
                        .arena
                        .stages()
                        .iter()
                        .zip(self.arena.stage_progress())
                        .find(|(s, _)| s.name == stage.name)
                        // Not yet what a camera could see (rule 5): the scorer's vlm_truth will be.
                        .map_or(VlmTruth::Unknown, |(_, done)| VlmTruth::Visible { done });
                    let frames = match &setup.config.vlm {
                        VlmBackend::OpenAi(_) => {
                            if let Ok(png) = self.arena.render().to_png() {
                                self.frames.push_back(png);
                            }
                            while self.frames.len() > 5 {
                                self.frames.pop_front();
                            }
                            self.frames.iter().cloned().collect()
                        }
                        _ => Vec::new(),
                    };
                    vlm.ask(VlmQuery {
                        step,
                        stage: active,
                        question: question.clone(),
                        frames,
                        truth,
                    });
                    asked = Some(question.clone());
                }
            }
            let mut event = false;
            if self.pace.due(step) {
                let evidence = Evidence {
                    step: record.arena_step,
                    proprio: std::mem::take(&mut self.proprio),
                    chunks: self.executed_chunk.take().into_iter().collect(),
                    keypoints: record.observation.keypoints.clone(),
                    vlm: verdict,
                };
                let judged = program.verify(&evidence);
                let judgment = match judged {
                    Ok(j) => j,
                    Err(e) => {
                        self.note_cost();
                        self.fail(&e);
                        self.push(record);
                        return;
                    }
                };
                let decision = self.pace.judge(
                    active,
                    stage.verify.k,
                    stage.verify.w,
                    PaceEvidence::of_query(&stage.verify, judgment.done, &evidence),
                );
                event = decision.event;
                record.query = Some(QueryRecord {
                    evidence,
                    judgment,
                    vlm_asked: asked,
                    vlm_answers: answers,
                    decision,
                });
            }
            self.note_cost();
            let updated = self
                .program
                .as_mut()
                .map(|p| p.update(event, &record.observation).cloned());
            self.note_cost();
            match updated {
                Some(Ok(next)) => {
                    if next.active != active {
                        self.transitions.push((step, stage.name.clone()));
                    }
                    record.event = event;
                    record.memory_after = Some(next);
                }
                Some(Err(e)) => {
                    self.fail(&e);
                    self.push(record);
                    return;
                }
                None => {}
            }
        }
        self.push(record);
    }

    /// Digest and keep a finished step, advance the clock, decide whether the episode ends.
    fn push(&mut self, mut record: StepRecord) {
        record.truth = self
            .arena
            .stages()
            .iter()
            .zip(self.arena.stage_progress())
            .map(|(s, d)| (s.name.clone(), d))
            .collect();
        for v in &record.executed {
            self.digest.update(v.to_le_bytes());
        }
        self.digest.update([u8::from(record.event)]);
        if let Some(m) = &record.memory_after {
            self.digest.update(m.active.to_le_bytes());
        }
        self.observation = record.observation.clone();
        if self.ended.is_none() {
            if self.arena.goal_reached() {
                self.ended = Some("goal");
            } else if self
                .memory()
                .is_some_and(|m| m.active as usize >= m.plan.len())
            {
                self.ended = Some("plan done");
            } else if self.arena.is_done() {
                self.ended = Some("step limit");
            }
        }
        self.control_step += 1;
        if self.record_steps {
            self.steps.push(record);
        }
    }

    fn finish_if_done(&mut self, setup: RunSetup<'_>) -> Option<Finished> {
        let ended = self.ended?;
        if self.reported {
            return None;
        }
        self.reported = true;
        let stages: Vec<(String, bool)> = self
            .arena
            .stages()
            .iter()
            .zip(self.arena.stage_progress())
            .map(|(s, d)| (s.name.clone(), d))
            .collect();
        let digest: String = std::mem::take(&mut self.digest)
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        let outcome = EpisodeOutcome {
            index: self.job.index,
            task: self.job.task.id.clone(),
            category: self.job.task.category.as_str().into(),
            seed: self.job.seed,
            mode: setup.mode,
            csr: self.arena.csr(),
            tsr: self.arena.tsr(),
            stages,
            control_steps: self.control_step,
            arena_steps: self.arena.step_index(),
            ended: ended.into(),
            failure: self.failure.clone(),
            transitions: std::mem::take(&mut self.transitions),
            fuel_peak: self.fuel_peak,
            memory_peak: self.memory_peak,
            held_chunks: self.held_chunks,
            clamped_chunks: self.clamped_chunks,
            digest,
        };
        let steps = if setup.config.record_steps {
            std::mem::take(&mut self.steps)
        } else {
            Vec::new()
        };
        self.program = None;
        self.vlm = None;
        Some(Finished {
            meta: self.meta.clone(),
            steps,
            outcome,
        })
    }
}
