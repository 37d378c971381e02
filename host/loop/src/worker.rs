//! A worker thread: its own policy session (a local ONNX policy, or a connection to a velocity
//! server) and guided sampler, running lockstep blocks.

use std::sync::mpsc;

use hymes_env::ActionSpace;
use hymes_policy::{
    ActionAdapter, FieldError, GuidedSampler, MotorPolicy, PolicyObservation, PolicySpec, RgbFrame,
    SafetyEnvelope, SampleError, so101_adapter,
};
use hymes_runtime::Program;

use crate::config::Actor;
use crate::episode::Slot;
use crate::job::{Finished, Job, LoopError, RunSetup};
use crate::steering::{Guide, Sampled, sample_guided};

/// The adapter (actions to end-effector terms) and envelope of an action space.
fn action_space_parts(space: ActionSpace) -> (ActionAdapter, SafetyEnvelope) {
    match space {
        ActionSpace::So101JointPositions => (so101_adapter(), SafetyEnvelope::so101()),
    }
}

/// What one live episode shows the policy this control step.
struct Shown {
    vector: Vec<f32>,
    state: Vec<f64>,
    frames: Vec<RgbFrame>,
    instruction: String,
}

/// A worker thread's own policy session and sampler.
pub(crate) struct Worker<'a> {
    setup: RunSetup<'a>,
    policy: Option<Box<dyn MotorPolicy>>,
    spec: PolicySpec,
    sampler: GuidedSampler,
}

impl<'a> Worker<'a> {
    pub(crate) fn new(setup: RunSetup<'a>) -> Result<Worker<'a>, LoopError> {
        let factory = setup.backends.policy;
        // The expert acts: shapes only (no ONNX Runtime session, no server connection kept).
        let (spec, policy) = match setup.actor {
            Actor::Expert => (factory.spec()?, None),
            Actor::Policy => {
                let p = factory.open()?;
                (p.spec().clone(), Some(p))
            }
        };
        if !spec.fixed_batch
            && let Some(p) = &policy
            && let Some(max) = p.max_batch()
            && setup.config.batch > max
        {
            return Err(LoopError::Policy {
                policy: factory.describe(),
                message: format!(
                    "the loop runs {} episodes a batch, the server takes at most {max} (use --batch {max})",
                    setup.config.batch
                ),
            });
        }
        Ok(Worker {
            setup,
            sampler: GuidedSampler::new(spec.steps, spec.convention),
            spec,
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
            if space.dim() != self.spec.action_dim {
                return Err(LoopError::ActionSpace {
                    dim: self.spec.action_dim,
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
                slots[i].select();
            }
            let active: Vec<usize> = active.into_iter().filter(|i| slots[*i].live()).collect();
            let chunks = match setup.actor {
                Actor::Policy => self.sample(&mut slots, &active, &adapter)?,
                Actor::Expert => active.iter().map(|_| None).collect(),
            };
            // An episode whose program reward failed while sampling has ended: nothing runs.
            for (&i, chunk) in active.iter().zip(chunks) {
                if slots[i].live() {
                    slots[i].execute(
                        chunk,
                        self.spec.horizon,
                        self.spec.action_dim,
                        &envelope,
                        setup,
                    );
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

    /// One guided chunk per active episode, in one batched sampling call. A remote policy's
    /// failure ends the episodes of the call (`policy-server`, the arm held) and returns no
    /// chunks; the next call reconnects.
    fn sample(
        &mut self,
        slots: &mut [Slot],
        active: &[usize],
        adapter: &ActionAdapter,
    ) -> Result<Vec<Option<Sampled>>, LoopError> {
        match self.sample_or_fail(slots, active, adapter) {
            Err(Failed::Remote(message)) => {
                for &i in active {
                    if slots[i].live() {
                        slots[i].policy_failed(&message);
                    }
                }
                Ok(active.iter().map(|_| None).collect())
            }
            Err(Failed::Run(e)) => Err(e),
            Ok(out) => Ok(out),
        }
    }

    fn sample_or_fail(
        &mut self,
        slots: &mut [Slot],
        active: &[usize],
        adapter: &ActionAdapter,
    ) -> Result<Vec<Option<Sampled>>, Failed> {
        let Some(policy) = self.policy.as_mut() else {
            return Ok(active.iter().map(|_| None).collect());
        };
        let spec = &self.spec;
        // A local policy's calls all have the same shape: `batch` rows, each episode in the row
        // its seed gives (seeds of a block are distinct mod batch), idle rows zero. ONNX
        // Runtime's kernels pick their path by batch size, so a varying batch would make an
        // episode's numbers depend on which others happen to run beside it. A remote policy
        // gets one row per live episode (an idle row costs a real model's time).
        let rows = if spec.fixed_batch {
            self.setup.config.batch.max(1)
        } else {
            active.len()
        };
        let row: Vec<usize> = if spec.fixed_batch {
            active
                .iter()
                .map(|&i| (slots[i].seed() % rows as u64) as usize)
                .collect()
        } else {
            (0..active.len()).collect()
        };
        let mut row_episode: Vec<Option<usize>> = vec![None; rows];
        for (k, &r) in row.iter().enumerate() {
            match row_episode.get_mut(r) {
                Some(slot @ None) => *slot = Some(k),
                _ => {
                    return Err(Failed::Run(LoopError::Sampling(format!(
                        "two episodes of one batch share row {r} (seeds must be distinct mod {rows})"
                    ))));
                }
            }
        }
        // What each live episode shows the policy, as its spec asks.
        let mut shown = Vec::with_capacity(active.len());
        for &i in active {
            let slot = &slots[i];
            let vector = match spec.needs.vector {
                Some(dim) => {
                    let input = slot.policy_input();
                    if input.len() != dim {
                        return Err(Failed::Run(LoopError::Sampling(format!(
                            "the environment gives the policy {} numbers, its manifest expects {dim}",
                            input.len()
                        ))));
                    }
                    input
                }
                None => Vec::new(),
            };
            let frames = if spec.needs.cameras.is_empty() {
                Vec::new()
            } else {
                slot.policy_frames(&spec.needs.cameras)
                    .map_err(|e| Failed::Run(LoopError::Sampling(e)))?
            };
            shown.push(Shown {
                vector,
                state: if spec.needs.state.is_some() {
                    slot.policy_state()
                } else {
                    Vec::new()
                },
                frames,
                instruction: slot.policy_instruction().to_string(),
            });
        }
        let observations: Vec<PolicyObservation<'_>> = row_episode
            .iter()
            .map(|k| match k {
                Some(k) => PolicyObservation {
                    vector: &shown[*k].vector,
                    state: &shown[*k].state,
                    frames: &shown[*k].frames,
                    instruction: &shown[*k].instruction,
                },
                None => PolicyObservation::EMPTY,
            })
            .collect();
        let contexts = policy.condition(&observations).map_err(Failed::field)?;
        // Each active episode's noise, lambda, guidance and program reward, from its own core.
        let mut guides: Vec<Guide<'_>> = slots
            .iter_mut()
            .enumerate()
            .filter(|(i, _)| active.contains(i))
            .map(|(_, slot)| slot.guide(adapter, spec))
            .collect();
        let lambdas: Vec<Option<f64>> = guides.iter().map(|g| g.lambda).collect();
        let mut by_row: Vec<Option<&mut Guide<'_>>> = (0..rows).map(|_| None).collect();
        for (guide, &r) in guides.iter_mut().zip(&row) {
            by_row[r] = Some(guide);
        }
        let sampled = sample_guided(&mut self.sampler, &mut **policy, spec, &contexts, by_row);
        let samples = match sampled {
            Ok(s) => s,
            Err(SampleError::Field(FieldError::Remote(m))) => return Err(Failed::Remote(m)),
            Err(e) => return Err(Failed::Run(LoopError::Sampling(e.to_string()))),
        };
        // A program reward that failed ends its episode (typed), before its chunk runs.
        let failed: Vec<(usize, hymes_runtime::ProgramError)> = guides
            .into_iter()
            .zip(active)
            .filter_map(|(g, &i)| g.failure().map(|e| (i, e)))
            .collect();
        for (i, e) in failed {
            slots[i].program_failed(&e);
        }
        let mut samples: Vec<Option<hymes_policy::Sample>> =
            samples.into_iter().map(Some).collect();
        let mut out = Vec::with_capacity(active.len());
        for (k, &r) in row.iter().enumerate() {
            out.push(samples[r].take().map(|s| Sampled::new(spec, s, lambdas[k])));
        }
        Ok(out)
    }
}

/// Why a sampling call failed: the policy server (the episodes end, the run goes on) or the run.
enum Failed {
    Remote(String),
    Run(LoopError),
}

impl Failed {
    fn field(e: FieldError) -> Self {
        match e {
            FieldError::Remote(m) => Failed::Remote(m),
            e => Failed::Run(LoopError::Sampling(e.to_string())),
        }
    }
}
