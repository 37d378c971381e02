//! Replay: re-run a program's verification (V) and memory update (U) on the evidence a trace
//! recorded, without the policy, the arena or the VLM.
//!
//! The recorded steps fix everything the world did: the observations, the PACE evidence at each
//! query (proprioception, executed chunks, keypoints, the VLM's verdict). Replay walks them with
//! a fresh [`Pace`] configured as the run was, asking the program what it makes of the same
//! evidence. The same program reproduces the recorded stage transitions exactly (its calls are
//! deterministic); another program shows where its stage logic would have parted ways. What
//! replay cannot show is how the *world* would have changed had the program steered
//! differently: after the first divergence the evidence is the recorded program's, not its own.
//!
//! Replay judges as the run did (its header's settings and judge): a run judged by the oracle is
//! replayed with the oracle reading each step's recorded truth (`truth`, `truth_now`), so a
//! program with other stage names meets the same truth.
//!
//! A VLM verdict answers one stage's question. When the replayed program's active stage asks
//! another question (or none), the recorded verdict is dropped: it is not evidence about that stage.

use std::sync::Arc;

use hymes_runtime::types::Memory;
use hymes_runtime::{Program, ProgramError};
use serde::Serialize;

use crate::oracle::StageJudge;
use crate::pace::{Pace, PaceConfig};
use crate::record::{RunMeta, StepRecord};
use crate::stage_switch::{Oracle, OracleTruth, SwitchError, evidence_for, stage_switch};
use crate::trace::RecordedEpisode;

/// Where the replayed memory starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Start {
    /// The episode's recorded s_1: the program that recorded the trace.
    Recorded,
    /// The replayed program's own `init(instruction, o_1)`: another program.
    Init,
}

/// A stage transition: at the end of `control_step` the program left `stage_left`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Transition {
    pub control_step: u32,
    pub stage_left: String,
}

/// The active stage after a step's update.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ActiveStage {
    /// rho_{t+1}; the plan's length once the plan is done.
    pub index: u32,
    /// The stage's name; None once the plan is done.
    pub name: Option<String>,
}

/// The first control step after which the recorded and replayed programs disagree.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Divergence {
    pub control_step: u32,
    /// None where the recording has no memory (baseline, a failed update).
    pub recorded: Option<ActiveStage>,
    /// None where the replay stopped (a program error, its plan done).
    pub replayed: Option<ActiveStage>,
}

/// A replay that could not go on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    #[error(
        "episode {episode} has no recorded initial memory (a baseline run, or its init failed): \
         replay it with another program's own init"
    )]
    NoInitialMemory { episode: u32 },
    #[error("{0}")]
    Init(ProgramError),
    #[error("control step {control_step}: {error}")]
    Program {
        control_step: u32,
        error: ProgramError,
    },
}

impl ReplayError {
    /// The control step where it happened, if at one.
    pub fn control_step(&self) -> Option<u32> {
        match self {
            ReplayError::Program { control_step, .. } => Some(*control_step),
            _ => None,
        }
    }
}

impl Serialize for ReplayError {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let (kind, program_error) = match self {
            ReplayError::NoInitialMemory { .. } => ("no-initial-memory", None),
            ReplayError::Init(e) => ("init", Some(e.kind())),
            ReplayError::Program { error, .. } => ("program", Some(error.kind())),
        };
        let mut st = s.serialize_struct("ReplayError", 4)?;
        st.serialize_field("kind", kind)?;
        st.serialize_field("program_error", &program_error)?;
        st.serialize_field("control_step", &self.control_step())?;
        st.serialize_field("message", &self.to_string())?;
        st.end()
    }
}

/// What replaying one episode showed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayReport {
    pub episode: u32,
    pub task: String,
    pub start: Start,
    /// Steps the trace holds, and steps the replay went through.
    pub recorded_steps: u32,
    pub replayed_steps: u32,
    /// Transitions in the recording (from its memories), and in the replay.
    pub recorded: Vec<Transition>,
    pub replayed: Vec<Transition>,
    pub divergence: Option<Divergence>,
    pub error: Option<ReplayError>,
}

impl ReplayReport {
    /// The replay made the recorded transitions at the recorded steps, without error.
    pub fn matches(&self) -> bool {
        self.divergence.is_none() && self.error.is_none() && self.recorded == self.replayed
    }
}

/// Replay `episode` with `program`, starting from the recorded s_1 when the program's own
/// `init(instruction, o_1)` returns it (the same program does: its calls are deterministic),
/// otherwise from what its init returns. See [`replay_from`] to choose.
pub fn replay(program: &mut Program, run: &RunMeta, episode: &RecordedEpisode) -> ReplayReport {
    let meta = &episode.meta;
    let own = program
        .init(&meta.instruction, &meta.first_observation)
        .map(|m| Arc::new(m.clone()));
    let start = match (&own, &meta.initial_memory) {
        (Ok(own), Some(recorded)) if own == recorded => Start::Recorded,
        _ => Start::Init,
    };
    let first = match start {
        Start::Recorded => meta
            .initial_memory
            .clone()
            .ok_or(ReplayError::NoInitialMemory {
                episode: meta.index,
            }),
        Start::Init => own.map_err(ReplayError::Init),
    };
    walk(program, run, episode, start, first)
}

/// Replay `episode` with `program` from the chosen start.
pub fn replay_from(
    program: &mut Program,
    run: &RunMeta,
    episode: &RecordedEpisode,
    start: Start,
) -> ReplayReport {
    let meta = &episode.meta;
    let first = match start {
        Start::Recorded => meta
            .initial_memory
            .clone()
            .ok_or(ReplayError::NoInitialMemory {
                episode: meta.index,
            }),
        Start::Init => program
            .init(&meta.instruction, &meta.first_observation)
            .map(|m| Arc::new(m.clone()))
            .map_err(ReplayError::Init),
    };
    walk(program, run, episode, start, first)
}

fn walk(
    program: &mut Program,
    run: &RunMeta,
    episode: &RecordedEpisode,
    start: Start,
    first: Result<Arc<Memory>, ReplayError>,
) -> ReplayReport {
    let mut report = ReplayReport {
        episode: episode.meta.index,
        task: episode.meta.task.clone(),
        start,
        recorded_steps: u32::try_from(episode.steps.len()).unwrap_or(u32::MAX),
        replayed_steps: 0,
        recorded: recorded_transitions(&episode.steps),
        replayed: Vec::new(),
        divergence: None,
        error: None,
    };
    let mut replayed: Vec<Option<ActiveStage>> = Vec::with_capacity(episode.steps.len());
    // The program works on its own copy of s_t: start it from the chosen first memory.
    let mut memory = match first.and_then(|m| match program.set_memory(Memory::clone(&m)) {
        Ok(()) => Ok(m),
        Err(error) => Err(ReplayError::Program {
            control_step: 0,
            error,
        }),
    }) {
        Ok(m) => Some(m),
        Err(e) => {
            report.error = Some(e);
            None
        }
    };
    let mut pace = Pace::new(run.settings.pace.clone());
    let mut oracle_vote = Pace::new(PaceConfig::default());
    for step in &episode.steps {
        let Some(current) = memory.take() else {
            break;
        };
        let Some(stage) = current.plan.get(current.active as usize) else {
            // The plan is done: the loop would have ended the episode here.
            break;
        };
        // The same stage switch as the loop's, on the recorded evidence.
        let evidence = step
            .query
            .as_ref()
            .map(|q| evidence_for(stage, q.evidence.clone()));
        let oracle = (run.judge == StageJudge::Oracle).then_some(Oracle {
            truth: OracleTruth {
                stages: &step.truth,
                now: &step.truth_now,
            },
            vote: &mut oracle_vote,
        });
        let switched = stage_switch(
            program,
            &current,
            &mut pace,
            stage,
            evidence.as_ref(),
            &step.observation,
            oracle,
        );
        let next = match switched {
            Ok(s) => s.next,
            Err(SwitchError::Verify(error) | SwitchError::Update { error, .. }) => {
                report.error = Some(ReplayError::Program {
                    control_step: step.control_step,
                    error,
                });
                break;
            }
        };
        if next.active != current.active {
            report.replayed.push(Transition {
                control_step: step.control_step,
                stage_left: stage.name.clone(),
            });
        }
        replayed.push(Some(active_stage(&next)));
        report.replayed_steps += 1;
        memory = Some(next);
    }
    report.divergence = first_divergence(&episode.steps, &replayed, &report);
    report
}

fn active_stage(memory: &Memory) -> ActiveStage {
    ActiveStage {
        index: memory.active,
        name: memory
            .plan
            .get(memory.active as usize)
            .map(|s| s.name.clone()),
    }
}

/// Transitions as the recorded memories show them (s_t's stage left when s_{t+1} moved on).
fn recorded_transitions(steps: &[StepRecord]) -> Vec<Transition> {
    steps
        .iter()
        .filter_map(|s| {
            let (before, after) = (s.memory.as_ref()?, s.memory_after.as_ref()?);
            (before.active != after.active).then(|| Transition {
                control_step: s.control_step,
                stage_left: before
                    .plan
                    .get(before.active as usize)
                    .map(|st| st.name.clone())
                    .unwrap_or_default(),
            })
        })
        .collect()
}

/// The first step whose active stage after update (by index), or whose transition, differs.
fn first_divergence(
    steps: &[StepRecord],
    replayed: &[Option<ActiveStage>],
    report: &ReplayReport,
) -> Option<Divergence> {
    let left_at = |transitions: &[Transition], step: u32| {
        transitions
            .iter()
            .find(|t| t.control_step == step)
            .map(|t| t.stage_left.clone())
    };
    steps.iter().enumerate().find_map(|(i, s)| {
        let recorded = s.memory_after.as_deref().map(active_stage);
        let ours = replayed.get(i).cloned().flatten();
        // Stages are compared by position: another program names its stages its own way.
        let same = recorded.as_ref().map(|a| a.index) == ours.as_ref().map(|a| a.index)
            && left_at(&report.recorded, s.control_step)
                == left_at(&report.replayed, s.control_step);
        (!same).then_some(Divergence {
            control_step: s.control_step,
            recorded,
            replayed: ours,
        })
    })
}

#[cfg(test)]
mod tests;
