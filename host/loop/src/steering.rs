//! The steering core: one episode's control step and stage switch, whoever drives the episode.
//!
//! Two drivers run episodes over it, and neither copies a part of it:
//! - the batched arena worker ([`Slot`](crate::episode) in a worker's lockstep block; the robot
//!   runs through it too): it executes the rows in an [`Environment`](crate::Environment) and
//!   samples every live episode's chunk in one batched call;
//! - a served session ([`ServedEpisode`](crate::ServedEpisode)): a client executes the rows and
//!   its next request is the state they led to.
//!
//! A driver calls, per control step:
//!
//! ```text
//!   select(o_t)                      C, then Gamma: R_t grounded on o_t's keypoints
//!   guide(hold)       -> Guide       the sampler's inputs: noise, eq. 9's lambda_t, guidance,
//!                                    the program's own reward
//!   sample_guided(guides)            eq. 8 for every row of one call (the worker's lockstep
//!                                    batch, or a served episode's one row)
//!   envelope(Sampled) -> StepChunk   the safety envelope over the rows to execute
//!   record(chunk, After)             the step's record, with the state the rows led to
//!   switch(record, evidence, ...)    PACE evidence -> verify -> k-of-w vote -> update
//!   advance()                        the next control step
//! ```
//!
//! The stage switch is [`stage_switch`], the one function
//! [`replay`](crate::replay()) also calls, so a replay is faithful by construction. What the
//! core does not know: the world (an environment, a scorer, a client), the VLM (a driver hands
//! the core a query's verdict inside its evidence, and the traffic for the record), how an
//! episode ends. The drivers keep those.

use std::sync::Arc;

use hymes_policy::constraint as native;
use hymes_policy::{
    ActionAdapter, AdaptiveSchedule, Episode as SamplerEpisode, Guidance, GuidanceOptions,
    GuidedSampler, MotorPolicy, Objective, PolicySpec, RewardProvider, Rng, SafetyEnvelope, Sample,
    SampleError, ScheduleState,
};
use hymes_runtime::types::{Constraint, Evidence, Memory, Observation};
use hymes_runtime::{Program, ProgramError};

use crate::config::Prompt;
use crate::ground::{GroundError, ground};
use crate::pace::{Pace, PaceConfig};
use crate::program_reward::ProgramReward;
use crate::record::{QueryRecord, StepRecord, share};
use crate::stage_switch::{
    Oracle, OracleTruth, Query, SwitchError, evidence_for, memoryless_stage, stage_switch,
};

mod step;

use step::envelope_note;
pub(crate) use step::{After, Sampled, StepChunk, Traffic, held};

/// What shapes an episode's steering: PACE, eq. 9's schedule, the guidance options and the words
/// the policy is given.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Rules {
    pub pace: PaceConfig,
    pub schedule: AdaptiveSchedule,
    pub options: GuidanceOptions,
    pub prompt: Prompt,
}

/// Why a control step cannot go on: the program failed, or its constraint cannot be grounded.
#[derive(Debug)]
pub(crate) enum StepError {
    Program(ProgramError),
    Ground(GroundError),
}

/// What one episode gives the sampler this control step: its noise, lambda_t and, when it
/// steers, the guidance and the program that computes a custom reward.
pub(crate) struct Guide<'a> {
    pub noise: Vec<f32>,
    pub lambda: Option<f64>,
    guidance: Option<Guidance<'a>>,
    reward: Option<ProgramReward<'a>>,
}

impl<'a> Guide<'a> {
    /// The sampler's request for this episode, conditioned on `context`.
    pub(crate) fn episode<'b>(&'b mut self, context: &'b [f32]) -> SamplerEpisode<'b>
    where
        'a: 'b,
    {
        SamplerEpisode {
            context,
            noise: &self.noise,
            guidance: self.guidance.take(),
            provider: self.reward.as_mut().map(|p| p as &mut dyn RewardProvider),
        }
    }

    /// The program's reward failed while sampling: the episode ends with this, before its chunk
    /// runs.
    pub(crate) fn failure(self) -> Option<ProgramError> {
        self.reward.and_then(|r| r.failed)
    }
}

/// Guided sampling (eq. 8), one call for every row of `rows`: row r is conditioned on the r-th
/// of the equal parts of `contexts` and samples its episode's [`Guide`], or, for an idle row
/// (None), zero noise unsteered. The arena's worker samples its whole lockstep batch in one call
/// (a fixed batch for a local policy); a served episode samples one row.
pub(crate) fn sample_guided(
    sampler: &mut GuidedSampler,
    policy: &mut dyn MotorPolicy,
    spec: &PolicySpec,
    contexts: &[f32],
    rows: Vec<Option<&mut Guide<'_>>>,
) -> Result<Vec<Sample>, SampleError> {
    let cdim = contexts.len() / rows.len().max(1);
    let idle = vec![0.0; spec.horizon * spec.field_dim];
    let mut episodes: Vec<SamplerEpisode<'_>> = rows
        .into_iter()
        .enumerate()
        .map(|(r, guide)| {
            let context = &contexts[r * cdim..(r + 1) * cdim];
            match guide {
                Some(guide) => guide.episode(context),
                None => SamplerEpisode {
                    context,
                    noise: &idle,
                    guidance: None,
                    provider: None,
                },
            }
        })
        .collect();
    sampler.sample(policy, &mut episodes)
}

/// One episode's steering: its program instance (which holds its memory s_t), PACE's votes, the
/// noise stream, eq. 9's schedule state and the selected constraint.
pub(crate) struct Steering {
    program: Option<Program>,
    /// l: the task instruction the program was given.
    instruction: String,
    /// s_t as the loop shares it with the records: the program's memory, copied only when it
    /// changed (init, an update that changed it), so the steps of an unchanged memory hold one
    /// copy.
    memory: Option<Arc<Memory>>,
    pace: Pace,
    /// The oracle judge's vote over its judgments (used when the run's judge is the oracle).
    oracle: Pace,
    noise: Rng,
    schedule: AdaptiveSchedule,
    options: GuidanceOptions,
    prompt: Prompt,
    schedule_state: ScheduleState,
    residual: f64,
    residual_stage: Option<u32>,
    /// R_t this step, as selected (shared with the step records, and kept from the step before
    /// when the program selected the same again) and as grounded.
    constraint: Option<Arc<Constraint>>,
    grounded: Option<native::Constraint>,
    control_step: u32,
    /// Stage transitions: (control step, stage left).
    transitions: Vec<(u32, String)>,
    fuel_peak: u64,
    memory_peak: usize,
}

impl Steering {
    /// The steering of an episode of `program` (none: nothing steers, the baseline) under
    /// `instruction`; `noise_seed` starts its noise stream.
    pub(crate) fn new(
        program: Option<Program>,
        instruction: &str,
        noise_seed: u64,
        rules: Rules,
    ) -> Steering {
        Steering {
            program,
            instruction: instruction.to_string(),
            memory: None,
            pace: Pace::new(rules.pace),
            oracle: Pace::new(PaceConfig::default()),
            noise: Rng::new(noise_seed),
            schedule: rules.schedule,
            options: rules.options,
            prompt: rules.prompt,
            schedule_state: ScheduleState::default(),
            residual: 0.0,
            residual_stage: None,
            constraint: None,
            grounded: None,
            control_step: 0,
            transitions: Vec::new(),
            fuel_peak: 0,
            memory_peak: 0,
        }
    }

    /// s_1 = Init(l, o_1): the memory it returned (None without a program).
    pub(crate) fn init(
        &mut self,
        first: &Observation,
    ) -> Result<Option<Arc<Memory>>, ProgramError> {
        let Some(program) = self.program.as_mut() else {
            return Ok(None);
        };
        let init = program
            .init(&self.instruction, first)
            .map(|m| Arc::new(m.clone()));
        self.note_cost();
        let memory = init?;
        self.memory = Some(Arc::clone(&memory));
        Ok(Some(memory))
    }

    /// l, as the program was given it.
    pub(crate) fn instruction(&self) -> &str {
        &self.instruction
    }

    /// The instruction the policy gets now: l under [`Prompt::Task`]; under [`Prompt::Stage`]
    /// the active stage's sub-instruction when the program gives a non-empty one, else l.
    pub(crate) fn policy_instruction(&self) -> &str {
        self.prompt.words(self.memory.as_deref(), &self.instruction)
    }

    /// s_t (none without a program, when init failed, or once the episode is released).
    pub(crate) fn memory(&self) -> Option<&Arc<Memory>> {
        self.memory.as_ref()
    }

    /// The program's plan is done: nothing steers any more.
    pub(crate) fn plan_done(&self) -> bool {
        self.memory
            .as_ref()
            .is_some_and(|m| m.active as usize >= m.plan.len())
    }

    /// The program instance (its cost counters).
    pub(crate) fn program(&self) -> Option<&Program> {
        self.program.as_ref()
    }

    /// The control step now, from 0.
    pub(crate) fn control_step(&self) -> u32 {
        self.control_step
    }

    /// Stage transitions so far: (control step, stage left).
    pub(crate) fn transitions(&self) -> &[(u32, String)] {
        &self.transitions
    }

    /// Takes the transitions (the episode's outcome keeps them).
    pub(crate) fn take_transitions(&mut self) -> Vec<(u32, String)> {
        std::mem::take(&mut self.transitions)
    }

    /// The largest fuel of one program call and the largest memory, bytes, so far.
    pub(crate) fn peaks(&self) -> (u64, usize) {
        (self.fuel_peak, self.memory_peak)
    }

    /// Whether a PACE query is due at this control step.
    pub(crate) fn due(&self) -> bool {
        self.pace.due(self.control_step)
    }

    /// The next control step.
    pub(crate) fn advance(&mut self) {
        self.control_step += 1;
    }

    /// The episode is over: its program instance and memory go.
    pub(crate) fn release(&mut self) {
        self.program = None;
        self.memory = None;
    }

    /// Takes the last program call's cost into the peaks (after every program call, the
    /// sampler's reward calls included).
    pub(crate) fn note_cost(&mut self) {
        if let Some(p) = &self.program {
            let last = p.last_call();
            self.fuel_peak = self.fuel_peak.max(last.fuel_used);
            self.memory_peak = self.memory_peak.max(last.memory_bytes);
        }
    }

    /// R_t = C(s_t, o_t, l), grounded on o_t's keypoints. Without a program (or a memory) nothing
    /// is selected and nothing steers.
    pub(crate) fn select(&mut self, observation: &Observation) -> Result<(), StepError> {
        let previous = self.constraint.take();
        self.grounded = None;
        let Some(program) = self.program.as_mut().filter(|p| p.memory().is_some()) else {
            return Ok(());
        };
        let selected = program.select(observation, &self.instruction);
        self.note_cost();
        let selected = selected.map_err(StepError::Program)?;
        self.grounded = Some(ground(&selected, &observation.keypoints).map_err(StepError::Ground)?);
        self.constraint = Some(match previous {
            Some(p) if *p == selected => p,
            _ => Arc::new(selected),
        });
        Ok(())
    }

    /// Nothing is selected this step (the plan is done).
    pub(crate) fn coast(&mut self) {
        self.constraint = None;
        self.grounded = None;
    }

    /// This step's inputs to the sampler for a policy of `spec`: `hold` is the action-space row
    /// that holds the arm now (eq. 9's residual is measured there when a stage starts), `adapter`
    /// maps the chunk to the end effector.
    pub(crate) fn guide<'a>(
        &'a mut self,
        hold: &[f64],
        adapter: &'a ActionAdapter,
        spec: &'a PolicySpec,
    ) -> Guide<'a> {
        let noise = self.noise.normals(spec.horizon * spec.field_dim);
        let lambda = self.lambda(hold, adapter, spec);
        let grounded = self.grounded.as_ref();
        let guidance = match (grounded, lambda) {
            (Some(c), Some(lambda)) => Some(Guidance {
                objective: Objective {
                    constraint: c,
                    adapter,
                    normalization: &spec.normalization,
                },
                lambda,
                options: self.options,
            }),
            _ => None,
        };
        // The program computes a custom reward in its own instance.
        let custom = grounded.is_some_and(|c| c.custom.is_some());
        let reward = self
            .program
            .as_mut()
            .filter(|_| custom)
            .map(ProgramReward::new);
        Guide {
            noise,
            lambda,
            guidance,
            reward,
        }
    }

    /// Eq. 9's lambda for this step's constraint (None when nothing steers), measuring the
    /// residual at the held arm when a stage starts.
    fn lambda(&mut self, hold: &[f64], adapter: &ActionAdapter, spec: &PolicySpec) -> Option<f64> {
        let stage = self.memory.as_ref()?.active;
        // A program reward steers too (its residual is not measured here: the program's reward
        // runs only where the sampler needs it).
        let c = self
            .grounded
            .as_ref()
            .filter(|c| !c.terms.is_empty() || c.custom.is_some())?;
        if self.residual_stage != Some(stage) {
            self.residual = residual_at_hold(c, adapter, spec, &spec.widen(hold));
            self.residual_stage = Some(stage);
        }
        Some(
            self.schedule_state
                .lambda(&self.schedule, stage, self.residual),
        )
    }

    /// The safety envelope over the first `rows` rows (of `dim` numbers) of `sampled`, from the
    /// arm's row `hold` now. R on the sample is the next step's residual.
    pub(crate) fn envelope(
        &mut self,
        sampled: Sampled,
        rows: usize,
        dim: usize,
        envelope: &SafetyEnvelope,
        hold: &[f64],
    ) -> StepChunk {
        let head: Vec<f64> = sampled.chunk.iter().copied().take(rows * dim).collect();
        let enveloped = envelope.apply(hold, &head);
        if let Some(v) = sampled.value {
            self.residual = -v;
        }
        StepChunk {
            sampled: sampled.chunk,
            executed: enveloped.chunk,
            verdict: enveloped.verdict,
            value: sampled.value,
            lambda: sampled.lambda,
        }
    }

    /// The record of this control step: `chunk` executed, leading to `after`. The stage switch
    /// fills in its query, e_t and s_{t+1}.
    pub(crate) fn record(&self, chunk: StepChunk, after: After) -> StepRecord {
        StepRecord {
            control_step: self.control_step,
            arena_step: after.arena_step,
            time_s: after.time_s,
            envelope: envelope_note(&chunk.verdict),
            executed: chunk.executed,
            sampled: chunk.sampled,
            joints: after.joints,
            ee_position: after.ee_position,
            gripper: after.gripper,
            memory: self.memory.clone(),
            constraint: self.constraint.clone(),
            constraint_value: chunk.value,
            lambda: chunk.lambda,
            query: None,
            event: false,
            memory_after: None,
            observation: after.observation,
            truth: Vec::new(),
            truth_now: Vec::new(),
            oracle: None,
            frame: after.frame,
        }
    }

    /// The stage switch of this step (V -> vote -> U) on `record`'s o_{t+1}: `evidence` is the
    /// PACE query's when one is due ([`Self::due`]), `traffic` the step's VLM traffic for its
    /// record, `truth` the scorer's when the oracle judges. Fills in `record`'s query, e_t, the
    /// oracle's decision and s_{t+1}; a failed call is returned (what was decided before it is
    /// in `record`). Without an active stage nothing is switched.
    pub(crate) fn switch(
        &mut self,
        record: &mut StepRecord,
        evidence: Option<Evidence>,
        traffic: Traffic,
        truth: Option<OracleTruth<'_>>,
    ) -> Result<(), ProgramError> {
        let step = self.control_step;
        // A handle on s_t, not a copy: the active stage is read from it while the memory changes.
        let Some(current) = self.memory.clone() else {
            return Ok(());
        };
        let Some(stage) = current.plan.get(current.active as usize) else {
            return Ok(());
        };
        let evidence = evidence.map(|e| evidence_for(stage, e));
        let Some(program) = self.program.as_mut() else {
            return Ok(());
        };
        let switched = stage_switch(
            program,
            &current,
            &mut self.pace,
            stage,
            evidence.as_ref(),
            &record.observation,
            truth.map(|truth| Oracle {
                truth,
                vote: &mut self.oracle,
            }),
        );
        self.note_cost();
        let query_record = |query: Option<Query>| {
            query.zip(evidence).map(|(q, evidence)| QueryRecord {
                evidence,
                judgment: q.judgment,
                vlm_asked: traffic.asked,
                vlm_answers: traffic.answers,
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
                record.oracle = s.oracle;
                self.memory = Some(Arc::clone(&s.next));
                record.memory_after = Some(s.next);
                Ok(())
            }
            Err(SwitchError::Verify(e)) => Err(e),
            Err(SwitchError::Update {
                error,
                query,
                event,
                oracle,
            }) => {
                record.query = query_record(query);
                record.event = event;
                record.oracle = oracle;
                Err(error)
            }
        }
    }

    /// The memoryless stage choice (the hierarchical arm) on `observation` with this step's
    /// `evidence`: the program from init, advanced through its plan while each stage's check
    /// holds, under PACE's sources (no VLM, no vote). Returns whether the active stage changed.
    pub(crate) fn choose_memoryless(
        &mut self,
        observation: &Observation,
        evidence: &Evidence,
    ) -> Result<bool, ProgramError> {
        let Some(program) = self.program.as_mut() else {
            return Ok(false);
        };
        let before = self.memory.as_ref().map(|m| m.active);
        let chosen = memoryless_stage(
            program,
            &self.instruction,
            observation,
            evidence,
            self.pace.sources(),
        );
        self.note_cost();
        let memory = chosen?;
        let changed = before != Some(memory.active);
        self.memory = Some(share(self.memory.as_ref(), &memory));
        Ok(changed)
    }

    /// A memoryless step's stage switch: the next step's stage chosen afresh from what this
    /// step left in view (no memory to switch); a change is a transition from the stage active
    /// now. Fills in `record`'s s_{t+1}.
    pub(crate) fn switch_memoryless(
        &mut self,
        record: &mut StepRecord,
        evidence: &Evidence,
    ) -> Result<(), ProgramError> {
        let step = self.control_step;
        let left = self
            .memory
            .as_ref()
            .and_then(|m| m.plan.get(m.active as usize))
            .map(|stage| stage.name.clone());
        let chosen = self.choose_memoryless(&record.observation, evidence);
        if let (Ok(true), Some(name)) = (&chosen, left) {
            self.transitions.push((step, name));
        }
        record.memory_after = self.memory.clone();
        chosen.map(|_| ())
    }
}

/// c = -R of the chunk that holds the arm at `hold` (a row of the field's width) for the whole
/// horizon: eq. 9's residual when a stage starts (0 when R cannot be computed there).
fn residual_at_hold(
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

#[cfg(test)]
mod tests;
