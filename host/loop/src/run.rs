//! Running jobs: lockstep batches of episodes on worker threads.
//!
//! Each worker owns a policy session and samples the chunks of its whole batch with one batched
//! velocity call per Euler step. A batch is a pure function of the jobs (same task, seeds in the
//! same block of [`LoopConfig::batch`]), and every episode has its own environment, perception,
//! noise stream, VLM, PACE vote and program instance, so an episode's result does not depend on
//! thread count, scheduling or which other jobs ran.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;

use hymes_env::{Simulator, TaskSpec};
use hymes_runtime::Program;

use crate::config::{Actor, LoopConfig};
use crate::record::{EpisodeMeta, EpisodeOutcome, Mode, StepRecord};
use crate::worker::Worker;

/// One episode to run.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    /// Position in the run (reports and traces are ordered by it).
    pub index: u32,
    pub task: TaskSpec,
    pub seed: u64,
}

/// The jobs of `tasks` with seeds `first_seed..first_seed + episodes` each (the task's own
/// protocol count when `episodes` is None), indexed in order.
pub fn jobs(tasks: &[TaskSpec], episodes: Option<u32>, first_seed: u64) -> Vec<Job> {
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
    #[error("cannot open the policy {policy}: {message}")]
    Policy { policy: String, message: String },
    #[error(
        "the policy's actions ({dim} numbers a row) do not fit the environment's {space} ({expected})"
    )]
    ActionSpace {
        dim: usize,
        space: String,
        expected: usize,
    },
    #[error("HyMeS mode needs a program")]
    NoProgram,
    #[error("policy inference failed: {0}")]
    Sampling(String),
    #[error("cannot start an episode of {task} (seed {seed}): {message}")]
    Environment {
        task: String,
        seed: u64,
        message: String,
    },
}

/// What a run needs besides its jobs.
#[derive(Clone, Copy)]
pub struct RunSetup<'a> {
    /// Starts each episode's environment and scorer.
    pub simulator: &'a dyn Simulator,
    /// The motor policy: a local folder, a remote folder or a server's address.
    pub policy: &'a hymes_policy::PolicySource,
    /// The loaded program (each episode runs in its own fresh instance of it).
    pub program: Option<&'a Program>,
    pub mode: Mode,
    pub actor: Actor,
    pub config: &'a LoopConfig,
}

impl std::fmt::Debug for RunSetup<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunSetup")
            .field("policy", &self.policy)
            .field("mode", &self.mode)
            .field("actor", &self.actor)
            .finish_non_exhaustive()
    }
}

/// Runs `jobs`, calling `on_finished` on the caller's thread as each episode ends (in completion
/// order), and returns the outcomes in job order.
///
/// Finished episodes reach the caller through a channel of [`finished_bound`] places: a worker
/// whose episode ends while that many wait for the caller blocks until the caller takes one, so
/// a slow caller (a trace writer) holds the workers back instead of piling up episodes. The
/// loop itself keeps nothing of an episode once the caller has it.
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
    let (tx, rx) = mpsc::sync_channel::<Result<Finished, LoopError>>(finished_bound(workers));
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

/// How many finished episodes may wait for [`run`]'s caller at once with `workers` workers: one
/// per worker.
pub fn finished_bound(workers: usize) -> usize {
    workers.max(1)
}

/// Jobs grouped into lockstep batches: the same task, seeds in the same block of `batch`.
pub fn blocks(jobs: &[Job], batch: usize) -> Vec<Vec<Job>> {
    let mut out: Vec<Vec<Job>> = Vec::new();
    for job in jobs {
        let key = |j: &Job| {
            (
                j.task.id.clone(),
                j.task.instruction.clone(),
                j.seed / batch.max(1) as u64,
            )
        };
        match out.iter_mut().find(|b| key(&b[0]) == key(job)) {
            Some(b) => b.push(job.clone()),
            None => out.push(vec![job.clone()]),
        }
    }
    out
}
