//! A worker thread: its own policy session and guided sampler, running lockstep blocks.

use std::sync::mpsc;

use hymes_env::ActionSpace;
use hymes_policy::constraint as native;
use hymes_policy::{
    ActionAdapter, Episode as SamplerEpisode, Guidance, GuidedSampler, Normalization, Objective,
    Policy, RewardProvider, SafetyEnvelope, so101_adapter,
};
use hymes_runtime::Program;

use crate::config::Actor;
use crate::episode::{Sampled, Slot};
use crate::program_reward::ProgramReward;
use crate::run::{Finished, Job, LoopError, RunSetup};

/// The adapter (actions to end-effector terms) and envelope of an action space.
fn action_space_parts(space: ActionSpace) -> (ActionAdapter, SafetyEnvelope) {
    match space {
        ActionSpace::So101JointPositions => (so101_adapter(), SafetyEnvelope::so101()),
    }
}

/// A worker thread's own policy session and sampler.
pub(crate) struct Worker<'a> {
    setup: RunSetup<'a>,
    policy: Option<Policy>,
    sampler: GuidedSampler,
    norm: Normalization,
    horizon: usize,
    dim: usize,
}

impl<'a> Worker<'a> {
    pub(crate) fn new(setup: RunSetup<'a>) -> Result<Worker<'a>, LoopError> {
        let policy = Policy::load(setup.policy_dir).map_err(|e| LoopError::Policy {
            dir: setup.policy_dir.to_path_buf(),
            message: e.to_string(),
        })?;
        let m = policy.manifest.clone();
        // The expert needs no policy session (nor ONNX Runtime) beyond the manifest check.
        let policy = (setup.actor == Actor::Policy).then_some(policy);
        Ok(Worker {
            setup,
            sampler: GuidedSampler::new(m.sampling.steps, m.sampling.time_convention),
            norm: m.action_normalization(),
            horizon: m.actions.horizon,
            dim: m.actions.dim,
            policy,
        })
    }

    pub(crate) fn run_block(
        &mut self,
        block: &[Job],
        programs: Vec<Option<Program>>,
        tx: &mpsc::SyncSender<Result<Finished, LoopError>>,
    ) -> Result<(), LoopError> {
        let setup = self.setup;
        let mut slots = Vec::with_capacity(block.len());
        for (job, program) in block.iter().zip(programs) {
            let slot = Slot::start(job, program, setup)?;
            let space = slot.action_space();
            if space.dim() != self.dim {
                return Err(LoopError::ActionSpace {
                    dim: self.dim,
                    space: format!("{space:?}"),
                    expected: space.dim(),
                });
            }
            slots.push(slot);
        }
        let parts = slots.first().map(|s| action_space_parts(s.action_space()));
        let Some((adapter, envelope)) = parts else {
            return Ok(());
        };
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
                Actor::Policy => self.sample(&mut slots, &active, &adapter)?,
                Actor::Expert => active.iter().map(|_| None).collect(),
            };
            // An episode whose program reward failed while sampling has ended: nothing runs.
            for (&i, chunk) in active.iter().zip(chunks) {
                if slots[i].live() {
                    slots[i].execute(chunk, self.horizon, self.dim, &envelope, setup);
                }
            }
            for &i in &active {
                if slots[i].live() {
                    slots[i].verify_and_update(setup);
                }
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
        adapter: &ActionAdapter,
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
        let mut instructions = vec![String::new(); rows];
        for (&i, &r) in active.iter().zip(&row) {
            instructions[r] = slots[i].policy_instruction().to_string();
            let input = slots[i].policy_input();
            if input.len() != odim {
                return Err(LoopError::Sampling(format!(
                    "the environment gives the policy {} numbers, its manifest expects {odim}",
                    input.len()
                )));
            }
            for (o, v) in obs[r * odim..(r + 1) * odim].iter_mut().zip(input) {
                *o = f64::from(v);
            }
        }
        let instructions: Vec<&str> = instructions.iter().map(String::as_str).collect();
        let contexts = policy
            .encode_instructed(&obs, &instructions)
            .map_err(|e| LoopError::Sampling(e.to_string()))?;
        let cdim = contexts.len() / rows;
        let n = self.horizon * self.dim;
        let mut noises: Vec<Vec<f32>> = vec![vec![0.0; n]; rows];
        for (&i, &r) in active.iter().zip(&row) {
            noises[r] = slots[i].steering.noise.normals(n);
        }
        // Residual and lambda per steered episode.
        let mut lambdas = Vec::with_capacity(active.len());
        for &i in active {
            let lambda = slots[i].lambda(
                adapter,
                &self.norm,
                self.horizon,
                &self.setup.config.schedule,
            );
            lambdas.push(lambda);
        }
        // Each active episode's grounded constraint and, when it asks for the program's own
        // reward, its program to compute it.
        let mut parts: Vec<(Option<&native::Constraint>, Option<ProgramReward<'_>>)> =
            active.iter().map(|_| (None, None)).collect();
        for (i, slot) in slots.iter_mut().enumerate() {
            if let Some(k) = active.iter().position(|&a| a == i) {
                let (constraint, program) = slot.constraint_and_program();
                let custom = constraint.is_some_and(|c| c.custom.is_some());
                parts[k] = (
                    constraint,
                    program.filter(|_| custom).map(ProgramReward::new),
                );
            }
        }
        let mut by_episode: Vec<_> = parts
            .iter_mut()
            .map(|(c, p)| Some((*c, p.as_mut())))
            .collect();
        let mut episodes: Vec<SamplerEpisode<'_>> = Vec::with_capacity(rows);
        for (r, episode) in row_episode.iter().enumerate() {
            let (constraint, provider) = episode
                .and_then(|k| by_episode[k].take())
                .unwrap_or((None, None));
            let guidance = match (constraint, episode.and_then(|k| lambdas[k])) {
                (Some(c), Some(lambda)) => Some(Guidance {
                    objective: Objective {
                        constraint: c,
                        adapter,
                        normalization: &self.norm,
                    },
                    lambda,
                    options: self.setup.config.options,
                }),
                _ => None,
            };
            episodes.push(SamplerEpisode {
                context: &contexts[r * cdim..(r + 1) * cdim],
                noise: &noises[r],
                guidance,
                provider: provider.map(|p| p as &mut dyn RewardProvider),
            });
        }
        let mut samples = self
            .sampler
            .sample(policy, &mut episodes)
            .map_err(|e| LoopError::Sampling(e.to_string()))?;
        drop(episodes);
        // A program reward that failed ends its episode (typed), before its chunk runs.
        let failed: Vec<(usize, hymes_runtime::ProgramError)> = parts
            .into_iter()
            .zip(active)
            .filter_map(|((_, p), &i)| p.and_then(|p| p.failed).map(|e| (i, e)))
            .collect();
        for (i, e) in failed {
            slots[i].program_failed(&e);
        }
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
