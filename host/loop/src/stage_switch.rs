//! The stage switch, verify (V) -> k-of-w vote -> update (U): the one function the episode loop
//! and [`replay`](crate::replay()) both call, so that a replay is faithful by construction.

use hymes_runtime::types::{Evidence, Judgment, Memory, Observation, Stage};
use hymes_runtime::{Program, ProgramError};

use crate::pace::{Evidence as PaceEvidence, Pace, PaceDecision};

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
    /// e_t: the vote fired.
    pub event: bool,
    /// s_{t+1}.
    pub next: Memory,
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

/// verify -> vote -> update for the active stage `active` (`stage` is the plan's entry there).
/// `evidence` is the query's when one is due at this step (already passed through
/// [`evidence_for`]); without it the vote is not touched and `update` sees no event.
pub(crate) fn stage_switch(
    program: &mut Program,
    pace: &mut Pace,
    active: u32,
    stage: &Stage,
    evidence: Option<&Evidence>,
    observation: &Observation,
) -> Result<Switched, SwitchError> {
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
    match program.update(event, observation) {
        Ok(next) => Ok(Switched {
            query,
            event,
            next: next.clone(),
        }),
        Err(error) => Err(SwitchError::Update {
            error,
            query,
            event,
        }),
    }
}
