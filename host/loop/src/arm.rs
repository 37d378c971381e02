//! The arms of a comparison: the same policy weights, seeds, noise, step limits and envelope
//! (EVALUATION.md rule 2); what differs is whether a program steers and who decides its stage
//! events.

use crate::oracle::StageJudge;
use crate::record::Mode;

/// One arm of the bench.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Arm {
    /// The policy alone, unsteered.
    Baseline,
    /// The program steers; PACE decides its stage events.
    Hymes,
    /// The program steers; the scorer's truth decides its stage events where it knows the stage
    /// (the motor ceiling, [`crate::oracle`]).
    Oracle,
}

impl Arm {
    /// Every arm, in the order tables show them.
    pub const ALL: [Arm; 3] = [Arm::Baseline, Arm::Hymes, Arm::Oracle];

    pub fn as_str(self) -> &'static str {
        match self {
            Arm::Baseline => "baseline",
            Arm::Hymes => "hymes",
            Arm::Oracle => "oracle",
        }
    }

    /// Whether the program steers.
    pub fn mode(self) -> Mode {
        match self {
            Arm::Baseline => Mode::Baseline,
            Arm::Hymes | Arm::Oracle => Mode::Hymes,
        }
    }

    /// Who decides the program's stage events (PACE for the baseline, which has none).
    pub fn judge(self) -> StageJudge {
        match self {
            Arm::Oracle => StageJudge::Oracle,
            Arm::Baseline | Arm::Hymes => StageJudge::Pace,
        }
    }

    /// The arm a run of `mode` under `judge` is.
    pub fn of(mode: Mode, judge: StageJudge) -> Arm {
        match (mode, judge) {
            (Mode::Baseline, _) => Arm::Baseline,
            (Mode::Hymes, StageJudge::Pace) => Arm::Hymes,
            (Mode::Hymes, StageJudge::Oracle) => Arm::Oracle,
        }
    }

    /// What the arm is, in a line (reports' protocol).
    pub fn description(self) -> &'static str {
        match self {
            Arm::Baseline => "the policy alone, unsteered, no program",
            Arm::Hymes => "the program steers; PACE's k-of-w vote decides its stage events",
            Arm::Oracle => {
                "the hymes arm's program and policy; a stage the scorer knows by name advances \
                 when its k-of-w vote over the truth (complete in order and its check holding \
                 now) fires, other stages by PACE (the motor ceiling)"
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
#[error("unknown arm {word:?}: expected baseline, hymes or oracle")]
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
            assert_eq!(Arm::of(arm.mode(), arm.judge()), arm);
        }
        let e = "pace".parse::<Arm>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown arm \"pace\": expected baseline, hymes or oracle"
        );
    }

    #[test]
    fn only_the_oracle_arm_is_judged_by_the_oracle() {
        assert_eq!(Arm::Oracle.judge(), StageJudge::Oracle);
        assert_eq!(Arm::Oracle.mode(), Mode::Hymes);
        assert_eq!(Arm::Hymes.judge(), StageJudge::Pace);
        assert_eq!(Arm::Baseline.mode(), Mode::Baseline);
    }
}
