//! The arms of a comparison: the same policy weights, seeds, noise, step limits and envelope
//! (EVALUATION.md rule 2); what differs is whether a program steers and who decides its stage
//! events.

use serde::{Deserialize, Serialize};

use crate::config::{LoopConfig, Prompt, StageChoice};
use crate::oracle::StageJudge;

/// Whether the program steered the policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The same policy, unsteered, no program.
    Baseline,
    /// The program's memory, constraints and PACE verification (HyMeS).
    Hymes,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Baseline => "baseline",
            Mode::Hymes => "hymes",
        }
    }
}

/// One arm of the bench. Every arm runs the same policy weights, seeds, noise, physics, step
/// limits and envelope; they differ in whether a program steers, who decides its stage events,
/// what the policy is told and where the active stage comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Arm {
    /// The policy alone, unsteered, told the task instruction.
    Baseline,
    /// The paper's method: the task instruction throughout; the program acts only through
    /// guidance and its stage bookkeeping (PACE decides its stage events).
    Hymes,
    /// The same program, the active stage's sub-instruction as the policy's prompt: an
    /// extension beyond the paper (a program commanding the policy at subtask granularity).
    HymesPrompted,
    /// The memoryless hierarchical baseline of `hymes-prompted`: the same prompt channel and
    /// steering, the stage chosen afresh at every step from that step's observation alone
    /// ([`StageChoice::Memoryless`]): what the prompts give without memory.
    Hierarchical,
    /// The program steers, the task instruction throughout; the scorer's truth decides its stage
    /// events where it knows the stage (the motor ceiling, [`crate::oracle`]).
    Oracle,
}

impl Arm {
    /// Every arm, in the order tables show them.
    pub const ALL: [Arm; 5] = [
        Arm::Baseline,
        Arm::Hymes,
        Arm::HymesPrompted,
        Arm::Hierarchical,
        Arm::Oracle,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Arm::Baseline => "baseline",
            Arm::Hymes => "hymes",
            Arm::HymesPrompted => "hymes-prompted",
            Arm::Hierarchical => "hierarchical",
            Arm::Oracle => "oracle",
        }
    }

    /// Whether the program runs (it steers in every arm but the baseline).
    pub fn mode(self) -> Mode {
        match self {
            Arm::Baseline => Mode::Baseline,
            _ => Mode::Hymes,
        }
    }

    /// Who decides the program's stage events (PACE for the baseline, which has none).
    pub fn judge(self) -> StageJudge {
        match self {
            Arm::Oracle => StageJudge::Oracle,
            _ => StageJudge::Pace,
        }
    }

    /// What the policy is told.
    pub fn prompt(self) -> Prompt {
        match self {
            Arm::HymesPrompted | Arm::Hierarchical => Prompt::Stage,
            Arm::Baseline | Arm::Hymes | Arm::Oracle => Prompt::Task,
        }
    }

    /// Where the active stage comes from.
    pub fn stage_choice(self) -> StageChoice {
        match self {
            Arm::Hierarchical => StageChoice::Memoryless,
            _ => StageChoice::Memory,
        }
    }

    /// `config` set up for this arm: its judge, prompt and stage choice.
    pub fn configure(self, config: &mut LoopConfig) {
        config.judge = self.judge();
        config.prompt = self.prompt();
        config.stage_choice = self.stage_choice();
    }

    /// The arm a run of `mode` under `config` (its judge, prompt and stage choice) is. A
    /// combination no arm names (the oracle with the stage's words) is read as the arm it
    /// differs from least: the oracle.
    pub fn of_config(mode: Mode, config: &LoopConfig) -> Arm {
        match (mode, config.judge, config.stage_choice, config.prompt) {
            (Mode::Baseline, ..) => Arm::Baseline,
            (Mode::Hymes, StageJudge::Oracle, ..) => Arm::Oracle,
            (Mode::Hymes, StageJudge::Pace, StageChoice::Memoryless, _) => Arm::Hierarchical,
            (Mode::Hymes, StageJudge::Pace, StageChoice::Memory, Prompt::Stage) => {
                Arm::HymesPrompted
            }
            (Mode::Hymes, StageJudge::Pace, StageChoice::Memory, Prompt::Task) => Arm::Hymes,
        }
    }

    /// What the arm is, in a line (reports' protocol).
    pub fn description(self) -> &'static str {
        match self {
            Arm::Baseline => "the policy alone, unsteered, no program; the task instruction",
            Arm::Hymes => {
                "the paper's method: the task instruction throughout; the program steers through \
                 guidance only; PACE's k-of-w vote decides its stage events"
            }
            Arm::HymesPrompted => {
                "the hymes arm's program and PACE, the active stage's sub-instruction as the \
                 policy's prompt (an extension beyond the paper)"
            }
            Arm::Hierarchical => {
                "a memoryless hierarchical baseline for hymes-prompted: the same program, prompt \
                 channel and steering, the stage chosen afresh every control step from that \
                 step's observation (init, then advance while each stage's own check holds now)"
            }
            Arm::Oracle => {
                "the hymes arm's program and policy, the task instruction; a stage the scorer \
                 knows by name advances when its k-of-w vote over the truth (complete in order \
                 and its check holding now) fires, other stages by PACE (the motor ceiling)"
            }
        }
    }
}

impl std::fmt::Display for Arm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An arm name that is none of the accepted ones.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown arm {word:?}: expected baseline, hymes, hymes-prompted, hierarchical or oracle")]
pub struct ArmError {
    pub word: String,
}

impl std::str::FromStr for Arm {
    type Err = ArmError;

    fn from_str(text: &str) -> Result<Arm, ArmError> {
        Arm::ALL
            .into_iter()
            .find(|a| a.as_str() == text.trim())
            .ok_or_else(|| ArmError { word: text.into() })
    }
}

impl serde::Serialize for Arm {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl<'de> serde::Deserialize<'de> for Arm {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Arm, D::Error> {
        let text = String::deserialize(d)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arms_read_their_names_and_refuse_others_listing_them() {
        for arm in Arm::ALL {
            assert_eq!(arm.as_str().parse::<Arm>(), Ok(arm));
            let mut config = LoopConfig::default();
            arm.configure(&mut config);
            assert_eq!(Arm::of_config(arm.mode(), &config), arm);
        }
        let e = "pace".parse::<Arm>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown arm \"pace\": expected baseline, hymes, hymes-prompted, hierarchical or oracle"
        );
    }

    #[test]
    fn only_the_oracle_arm_is_judged_by_the_oracle() {
        assert_eq!(Arm::Oracle.judge(), StageJudge::Oracle);
        assert_eq!(Arm::Oracle.mode(), Mode::Hymes);
        assert_eq!(Arm::Hymes.judge(), StageJudge::Pace);
        assert_eq!(Arm::Baseline.mode(), Mode::Baseline);
    }

    #[test]
    fn only_the_prompted_arms_tell_the_policy_the_stages_words() {
        for arm in Arm::ALL {
            let prompted = matches!(arm, Arm::HymesPrompted | Arm::Hierarchical);
            assert_eq!(arm.prompt() == Prompt::Stage, prompted, "{arm}");
        }
        assert_eq!(
            LoopConfig::default().prompt,
            Prompt::Task,
            "the paper's protocol"
        );
        assert_eq!(Arm::Hierarchical.stage_choice(), StageChoice::Memoryless);
        assert!(
            Arm::ALL
                .iter()
                .filter(|a| **a != Arm::Hierarchical)
                .all(|a| a.stage_choice() == StageChoice::Memory)
        );
    }
}
