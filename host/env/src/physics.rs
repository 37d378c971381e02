//! Whether a simulator varies its physical constants per episode (EVALUATION.md rule 1: a
//! program's threshold that copies a simulator constant must fail).

use std::{fmt, str::FromStr};

use serde::{Deserialize, Serialize};

/// How a simulator sets its episodes' physical constants (button travel, the tilt that counts a
/// pour, door travel, object sizes).
///
/// Text forms (`FromStr`, `Display`, serde): `nominal`, `varied`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PhysicsVariation {
    /// Every episode at the simulator's nominal constants (what reports made before the
    /// variation existed ran under).
    Nominal,
    /// Each constant drawn per episode from the episode's seed and task (the bench's default).
    #[default]
    Varied,
}

impl PhysicsVariation {
    pub fn as_str(self) -> &'static str {
        match self {
            PhysicsVariation::Nominal => "nominal",
            PhysicsVariation::Varied => "varied",
        }
    }
}

impl fmt::Display for PhysicsVariation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for PhysicsVariation {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "nominal" => Ok(PhysicsVariation::Nominal),
            "varied" => Ok(PhysicsVariation::Varied),
            other => Err(format!(
                "unknown physics {other:?}: expected nominal or varied"
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_forms_round_trip_and_varied_is_the_default() {
        for p in [PhysicsVariation::Nominal, PhysicsVariation::Varied] {
            assert_eq!(p.to_string().parse::<PhysicsVariation>(), Ok(p));
        }
        assert_eq!(PhysicsVariation::default(), PhysicsVariation::Varied);
        assert!("wobbly".parse::<PhysicsVariation>().is_err());
    }
}
