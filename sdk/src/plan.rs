//! The plan builder: `stage("pick butter", "pick up the butter").steer(...).check(...).ask(...)`.

use crate::{Constraint, Memory, ProprioCheck, Stage, Verification};

/// The paper's default vote: 3 of the last 5 judgments.
pub const DEFAULT_K: u32 = 3;
/// See [`DEFAULT_K`].
pub const DEFAULT_W: u32 = 5;

/// Builds one [`Stage`]; converts into it with `.into()` or [`StageBuilder::build`].
#[derive(Debug, Clone)]
pub struct StageBuilder {
    stage: Stage,
}

/// Start a stage with its name and the sub-instruction the policy receives.
pub fn stage(name: &str, instruction: &str) -> StageBuilder {
    StageBuilder {
        stage: Stage {
            name: name.into(),
            instruction: instruction.into(),
            constraint: Constraint::none(),
            verify: Verification {
                question: None,
                rule: Vec::new(),
                k: DEFAULT_K,
                w: DEFAULT_W,
            },
        },
    }
}

impl StageBuilder {
    /// The constraint applied while the stage is active.
    pub fn steer(mut self, constraint: impl Into<Constraint>) -> Self {
        self.stage.constraint = constraint.into();
        self
    }

    /// Add a proprioceptive check; all checks must hold for e_prop.
    pub fn check(mut self, check: ProprioCheck) -> Self {
        self.stage.verify.rule.push(check);
        self
    }

    /// The question put to the VLM about recent frames.
    pub fn ask(mut self, question: &str) -> Self {
        self.stage.verify.question = Some(question.into());
        self
    }

    /// No question for the VLM: the stage is judged on proprioception and keypoints only (a
    /// transient event such as a press, which a late VLM answer cannot time).
    pub fn without_question(mut self) -> Self {
        self.stage.verify.question = None;
        self
    }

    /// The vote: the stage completes when k of the last w judgments say done.
    pub fn vote(mut self, k: u32, w: u32) -> Self {
        self.stage.verify.k = k;
        self.stage.verify.w = w;
        self
    }

    /// The finished stage.
    pub fn build(self) -> Stage {
        self.stage
    }
}

impl From<StageBuilder> for Stage {
    fn from(builder: StageBuilder) -> Self {
        builder.stage
    }
}

impl Memory {
    /// A fresh memory over a plan: stage 0 active, no bindings, counters or latches.
    pub fn new<S: Into<Stage>>(plan: impl IntoIterator<Item = S>) -> Self {
        Memory {
            plan: plan.into_iter().map(Into::into).collect(),
            active: 0,
            bindings: Vec::new(),
            counters: Vec::new(),
            latches: Vec::new(),
            written: Default::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ee_below, reach};

    #[test]
    fn builder_sets_every_field() {
        let s: Stage = stage("press", "press the button")
            .steer(reach("button"))
            .check(ee_below(0.03))
            .ask("Is it pressed?")
            .vote(2, 4)
            .into();
        assert_eq!(s.name, "press");
        assert_eq!(s.constraint.terms.len(), 1);
        assert_eq!(s.verify.rule, vec![ProprioCheck::EeBelow(0.03)]);
        assert_eq!(s.verify.question.as_deref(), Some("Is it pressed?"));
        assert_eq!((s.verify.k, s.verify.w), (2, 4));
        let quiet: Stage = stage("press", "press").ask("?").without_question().into();
        assert_eq!(quiet.verify.question, None);
        let m = Memory::new([stage("a", "a"), stage("b", "b")]);
        assert_eq!(m.plan.len(), 2);
        assert_eq!(m.active, 0);
    }
}
