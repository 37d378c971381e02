//! A run's units: its jobs (one episode each) and their lockstep batches, what a worker needs
//! besides them ([`RunSetup`]), what it hands back ([`Finished`]) and why a run cannot run
//! ([`LoopError`]). The runner ([`run`](crate::run())), its workers and their episodes all speak
//! these; none of them is needed to name one.

use hymes_env::{Simulator, TaskSpec};
use hymes_runtime::Program;

use crate::backends::Backends;
use crate::config::{Actor, LoopConfig};
pub use crate::error::LoopError;
use crate::record::{EpisodeMeta, EpisodeOutcome, Mode, StepRecord};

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

/// What a run needs besides its jobs.
#[derive(Clone, Copy)]
pub struct RunSetup<'a> {
    /// Starts each episode's environment and scorer.
    pub simulator: &'a dyn Simulator,
    /// The policy sessions, each episode's perception and VLM, as the caller composed them.
    pub backends: Backends<'a>,
    /// The loaded program (each episode runs in its own fresh instance of it).
    pub program: Option<&'a Program>,
    pub mode: Mode,
    pub actor: Actor,
    pub config: &'a LoopConfig,
}

impl std::fmt::Debug for RunSetup<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunSetup")
            .field("backends", &self.backends)
            .field("mode", &self.mode)
            .field("actor", &self.actor)
            .finish_non_exhaustive()
    }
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
