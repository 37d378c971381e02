//! Running jobs: lockstep batches of episodes on worker threads.
//!
//! Each worker owns a policy session and samples the chunks of its whole batch with one batched
//! velocity call per Euler step. A batch is a pure function of the jobs (same task, seeds in the
//! same block of [`LoopConfig::batch`](crate::LoopConfig)), and every episode has its own
//! environment, perception, noise stream, VLM, PACE vote and program instance, so an episode's
//! result does not depend on thread count, scheduling or which other jobs ran.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;

use hymes_runtime::Program;

use crate::job::{Finished, Job, LoopError, RunSetup, blocks};
use crate::record::{EpisodeOutcome, Mode};
use crate::worker::Worker;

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
