//! The stage switch, verify (V) -> k-of-w vote -> update (U): the one function the episode loop
//! and [`replay`](crate::replay()) both call, so that a replay is faithful by construction. Under
//! the oracle judge ([`crate::oracle`]) the event comes from the scorer's truth where it knows the
//! active stage; verify and the vote still run when a query is due (recorded, not deciding).

use std::sync::Arc;

use hymes_runtime::types::{Evidence, Judgment, Memory, Observation, Stage};
use hymes_runtime::{Program, ProgramError};

use crate::oracle::{OracleDecision, oracle_decision};
use crate::pace::{Evidence as PaceEvidence, Pace, PaceDecision, RuleEvidence, Sources};

/// The scorer's truth at one step, for the oracle judge: its ordered stages with their
/// completion, and whether each check holds now.
#[derive(Debug, Clone, Copy)]
pub(crate) struct OracleTruth<'a> {
    pub stages: &'a [(String, bool)],
    pub now: &'a [bool],
}

/// The oracle judge of one episode: the step's truth and the vote its judgments go into.
#[derive(Debug)]
pub(crate) struct Oracle<'a> {
    pub truth: OracleTruth<'a>,
    /// PACE over the oracle's judgments (every source: the judgment is the truth's), one
    /// judgment a control step, with the stage's own k and w.
    pub vote: &'a mut Pace,
}

/// One query's verdicts: the program's judgment and what the vote made of it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Query {
    pub judgment: Judgment,
    pub decision: PaceDecision,
}

/// What one stage switch did.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Switched {
    /// The query, when one was due.
    pub query: Option<Query>,
    /// e_t: the vote fired, or the oracle's decision where it judged.
    pub event: bool,
    /// The oracle's decision, when it judged the active stage.
    pub oracle: Option<OracleDecision>,
    /// s_{t+1}: `current` itself when the update changed nothing.
    pub next: Arc<Memory>,
}

/// Which call failed.
#[derive(Debug)]
pub(crate) enum SwitchError {
    /// `verify` failed; nothing was voted or updated.
    Verify(ProgramError),
    /// `update` failed after the vote (its query is kept).
    Update {
        error: ProgramError,
        query: Option<Query>,
        event: bool,
        oracle: Option<OracleDecision>,
    },
}

/// The evidence as stage `stage` may use it: a VLM verdict about another question is dropped
/// (it is not evidence about this stage).
pub(crate) fn evidence_for(stage: &Stage, mut evidence: Evidence) -> Evidence {
    if evidence.vlm.as_ref().map(|v| v.question.as_str()) != stage.verify.question.as_deref() {
        evidence.vlm = None;
    }
    evidence
}

/// verify -> vote -> update for the active stage of `current` (s_t, as the program holds it;
/// `stage` is the plan's entry at `current.active`).
/// `evidence` is the query's when one is due at this step (already passed through
/// [`evidence_for`]); without it the vote is not touched and `update` sees no event. With
/// `oracle` (the run's judge is the oracle) a stage the scorer knows by name takes its event from
/// the truth instead: at every step, due query or not, the truth's judgment goes into the stage's
/// own k-of-w vote, and that vote's firing is e_t.
pub(crate) fn stage_switch(
    program: &mut Program,
    current: &Arc<Memory>,
    pace: &mut Pace,
    stage: &Stage,
    evidence: Option<&Evidence>,
    observation: &Observation,
    oracle: Option<Oracle<'_>>,
) -> Result<Switched, SwitchError> {
    let active = current.active;
    let mut query = None;
    let mut event = false;
    if let Some(evidence) = evidence {
        let judgment = program.verify(evidence).map_err(SwitchError::Verify)?;
        let decision = pace.judge(
            active,
            stage.verify.k,
            stage.verify.w,
            PaceEvidence::of_query(&stage.verify, judgment.done, evidence),
        );
        event = decision.event;
        query = Some(Query { judgment, decision });
    }
    let oracle = oracle.and_then(|o| {
        let mut decision = oracle_decision(&stage.name, o.truth.stages, o.truth.now)?;
        let voted = o.vote.judge(
            active,
            stage.verify.k,
            stage.verify.w,
            PaceEvidence {
                program_done: decision.judgment,
                rule: RuleEvidence::default(),
                vlm: None,
            },
        );
        decision.yes = voted.yes;
        decision.event = voted.event;
        Some(decision)
    });
    if let Some(decision) = &oracle {
        event = decision.event;
    }
    match program.update(event, observation) {
        Ok(next) => Ok(Switched {
            query,
            event,
            oracle,
            next: crate::record::share(Some(current), next),
        }),
        Err(error) => Err(SwitchError::Update {
            error,
            query,
            event,
            oracle,
        }),
    }
}

/// The memoryless stage choice (the hierarchical arm, [`crate::StageChoice::Memoryless`]):
/// `init` on `observation`, then through the plan while the scene shows progress: past a stage
/// whose check holds on `evidence`, and past a stage whose next one's check holds (a pick whose
/// place is done: the object lies where it was to go, no longer held). It stops at the first
/// stage that is neither visibly done nor followed by a visibly done one. A check is the program's
/// judgment under `sources`, as PACE would count it, on this one step's evidence (no vote).
/// Returns the memory it ends with; nothing from an earlier step enters it.
pub(crate) fn memoryless_stage(
    program: &mut Program,
    instruction: &str,
    observation: &Observation,
    evidence: &Evidence,
    sources: Sources,
) -> Result<Memory, ProgramError> {
    let holds = |program: &mut Program, memory: &Memory| -> Result<bool, ProgramError> {
        let Some(stage) = memory.plan.get(memory.active as usize) else {
            return Ok(false);
        };
        let evidence = evidence_for(stage, evidence.clone());
        let judgment = program.verify(&evidence)?;
        Ok(crate::pace::judgment_under(
            sources,
            &PaceEvidence::of_query(&stage.verify, judgment.done, &evidence),
        ))
    };
    let mut memory = program.init(instruction, observation)?.clone();
    // A plan of n stages advances at most n times; a program that claims more is cut there.
    let stages = memory.plan.len();
    for _ in 0..stages {
        if memory.active as usize >= memory.plan.len() {
            break;
        }
        if holds(program, &memory)? {
            memory = program.update(true, observation)?.clone();
            continue;
        }
        // Not visibly done: is the next stage? Look one ahead, and back off when it is not.
        let ahead = program.update(true, observation)?.clone();
        if ahead.active != memory.active && holds(program, &ahead)? {
            memory = program.update(true, observation)?.clone();
            continue;
        }
        program.set_memory(memory.clone())?;
        break;
    }
    Ok(memory)
}
