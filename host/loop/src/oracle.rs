//! The oracle-memory judge: the motor ceiling of EVALUATION.md rule 3.
//!
//! The oracle arm runs the HyMeS arm's program and policy; only who decides the stage events e_t
//! changes. Under [`StageJudge::Pace`] e_t is PACE's k-of-w vote over the program's judgments;
//! under [`StageJudge::Oracle`] it is the scorer's truth about the active stage wherever the
//! scorer knows that stage, so the program's memory (which stage is active, how many pours or
//! presses are done) follows the true task state. A task the oracle arm fails is motor-limited.
//!
//! | the program's active stage | e_t under the oracle |
//! |---|---|
//! | named as one of the scorer's ordered stages (`pick butter`, `pour 2`, `open microwave`) | the stage's own k-of-w vote (as the program declares it: 3 of 5 by default, 1 of 1 for a press) over one judgment a control step, "that stage is complete in the scorer's order **and** its check holds now" |
//! | any other name (`find the block`, `read the card`, `return to rest`) | the program's own PACE decision, exactly as in the HyMeS arm |
//!
//! So the oracle is PACE with a perfect judge: the judgments come from the truth, the vote that
//! debounces them is the program's. Why the vote: the scorer's truth says a pick is done at the
//! grasp, before the lift the program's own check waits for; with the bare truth as the event the
//! program steered to the container at the very grasp, and on development seeds 10000.. (`hymes
//! bench --seed 10000`) the transfer tasks fell from 83 % TSR under PACE to 47 %; through the
//! stage's vote they score as under PACE (83 %) and the counting and real tasks above it.
//!
//! Why "and holds now": the scorer latches a stage once done, but a program may go back (an
//! object let go outside its container is picked again). Latched truth alone would fire the pick
//! stage again at once, with nothing in the gripper; its check (holding the object) fires it when
//! the object is held again.
//!
//! Why PACE elsewhere: those stages are the program's own bookkeeping (a search that ends when
//! perception reports the thing, a placeholder `update` replaces once the card is read) or, for
//! `return to rest`, the last act of a task whose goal predicate (which ends the episode for
//! every arm) already asks for it. A stage named for a wrong binding (`put red block back on
//! pad 1` when the block came from pad 2) has no scorer counterpart either: the oracle replaces
//! the stage switch, not the program's bindings (which object, which place), which stay its own
//! from perception.
//!
//! Nothing of the truth reaches the program or the policy but e_t itself: `update` sees a bool.
//! The loop still runs `verify` and PACE's vote when a query is due, so a trace shows what PACE
//! would have decided beside what the oracle did.

use serde::{Deserialize, Serialize};

/// Who decides a stage event e_t.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StageJudge {
    /// PACE's k-of-w vote over the program's judgments (the HyMeS arm).
    #[default]
    Pace,
    /// The scorer's truth where it knows the stage, PACE elsewhere (the oracle-memory arm).
    Oracle,
}

impl StageJudge {
    pub fn as_str(self) -> &'static str {
        match self {
            StageJudge::Pace => "pace",
            StageJudge::Oracle => "oracle",
        }
    }
}

impl std::fmt::Display for StageJudge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What the oracle made of the active stage at one control step.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct OracleDecision {
    /// Position of the scorer's stage of the same name among its ordered stages.
    pub scorer_stage: u32,
    /// That stage is complete, in the scorer's order (latched).
    pub completed: bool,
    /// Its check holds now.
    pub holds: bool,
    /// The oracle's judgment: complete and holding.
    pub judgment: bool,
    /// Judgments in the stage's vote window that said done, after this one.
    pub yes: u32,
    /// e_t: the stage's k-of-w vote over the oracle's judgments fired.
    pub event: bool,
}

/// The oracle's judgment of the program stage named `stage`, from the scorer's ordered stages
/// with their completion (`truth`, [`Scorer::stages`](crate::Scorer::stages)) and whether each
/// check holds now (`now`, [`Scorer::stages_now`](crate::Scorer::stages_now)); `yes` and `event`
/// are the judgment alone until the stage's vote counts it (the stage switch does). None when no
/// scorer stage has that name (then PACE decides). The first stage of that name counts. A stage
/// `now` does not cover (a trace written before it was recorded) holds when it is complete.
pub fn oracle_decision(
    stage: &str,
    truth: &[(String, bool)],
    now: &[bool],
) -> Option<OracleDecision> {
    let (index, (_, completed)) = truth
        .iter()
        .enumerate()
        .find(|(_, (name, _))| name == stage)?;
    let holds = now.get(index).copied().unwrap_or(*completed);
    let judgment = *completed && holds;
    Some(OracleDecision {
        scorer_stage: u32::try_from(index).unwrap_or(u32::MAX),
        completed: *completed,
        holds,
        judgment,
        yes: u32::from(judgment),
        event: judgment,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(done: &[bool]) -> Vec<(String, bool)> {
        ["pick butter", "place butter in basket", "pour 1"]
            .iter()
            .zip(done)
            .map(|(n, d)| (n.to_string(), *d))
            .collect()
    }

    #[test]
    fn a_stage_fires_once_complete_and_holding() {
        let t = truth(&[true, false, false]);
        let d = oracle_decision("pick butter", &t, &[true, false, false]).expect("known");
        assert_eq!(
            (d.scorer_stage, d.completed, d.holds, d.event),
            (0, true, true, true)
        );
        let d =
            oracle_decision("place butter in basket", &t, &[true, false, false]).expect("known");
        assert_eq!((d.scorer_stage, d.event), (1, false));
    }

    #[test]
    fn a_complete_stage_whose_check_no_longer_holds_waits() {
        // picked, then dropped outside the basket: the program goes back to pick it again
        let t = truth(&[true, false, false]);
        let d = oracle_decision("pick butter", &t, &[false, false, false]).expect("known");
        assert!(d.completed && !d.holds && !d.event);
    }

    #[test]
    fn a_check_that_holds_out_of_order_is_not_complete() {
        // the butter in the basket before the scorer saw it picked does not count
        let t = truth(&[false, false, false]);
        let d =
            oracle_decision("place butter in basket", &t, &[false, true, false]).expect("known");
        assert!(!d.event);
    }

    #[test]
    fn stages_the_scorer_does_not_know_are_left_to_pace() {
        let t = truth(&[true, true, true]);
        for name in ["return to rest", "find the block", "pick the butter", ""] {
            assert_eq!(oracle_decision(name, &t, &[true; 3]), None, "{name}");
        }
    }

    #[test]
    fn without_current_truth_completion_decides() {
        let t = truth(&[true, false, false]);
        assert!(
            oracle_decision("pick butter", &t, &[])
                .expect("known")
                .event
        );
        assert!(!oracle_decision("pour 1", &t, &[]).expect("known").event);
    }

    #[test]
    fn judges_read_and_write_their_names() {
        for j in [StageJudge::Pace, StageJudge::Oracle] {
            let json = serde_json::to_string(&j).expect("json");
            assert_eq!(json, format!("\"{j}\""));
            assert_eq!(serde_json::from_str::<StageJudge>(&json).expect("back"), j);
        }
        assert_eq!(StageJudge::default(), StageJudge::Pace);
    }
}
