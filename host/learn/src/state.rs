//! The state file (`state.json` in the output folder): what a rerun needs to go on after the
//! last finished round. Written whole after round 0 and after every round (a temporary file
//! renamed over the old one, so a crash leaves one or the other). A round that was cut by a
//! crash is not in it; a rerun starts that round again in a clean folder. Paths are relative to
//! the output folder, so the folder can be moved.

use std::path::Path;

use hymes_artifact::Edit;
use serde::{Deserialize, Serialize};

use crate::LearnError;
use crate::agent::AgentRun;
use crate::validation::Evaluation;

/// Format of this file (2: evaluations are hymes-eval's reports; rounds keep build errors).
pub const STATE_FORMAT: u32 = 2;
/// Its name in the output folder.
pub const STATE_FILE: &str = "state.json";

/// What must match for a rerun to go on with this folder (the number of rounds may grow).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fingerprint {
    /// The program crate learning started from.
    pub program: String,
    pub tasks: Vec<String>,
    /// Development seeds `seed..seed + episodes` of every task.
    pub seed: u64,
    pub episodes: u32,
    pub actor: String,
    /// The agent, as [`crate::Agent::describe`] says (never a key).
    pub agent: String,
    pub margin: f64,
}

impl Fingerprint {
    /// The first field in which `self` and `other` differ.
    pub fn difference(&self, other: &Fingerprint) -> Option<&'static str> {
        [
            ("program", self.program == other.program),
            ("tasks", self.tasks == other.tasks),
            ("seed", self.seed == other.seed),
            ("episodes", self.episodes == other.episodes),
            ("actor", self.actor == other.actor),
            ("agent", self.agent == other.agent),
            ("margin", self.margin == other.margin),
        ]
        .into_iter()
        .find(|(_, same)| !same)
        .map(|(name, _)| name)
    }
}

/// A program learning kept (round 0: the one it started from).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Kept {
    pub round: u32,
    /// Its crate (relative to the output folder).
    pub source: String,
    /// The packed artifact.
    pub artifact: String,
    /// The artifact's content digest (`sha256:...`), the next kept program's parent.
    pub digest: String,
    /// Its run on the development seeds (with the trace the next round's agent reads).
    pub evaluation: Evaluation,
    /// Its lineage, oldest first.
    pub lineage: Vec<Edit>,
}

/// What became of one round's candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Round {
    pub round: u32,
    /// The digest of the program the agent revised.
    pub parent: String,
    pub agent: Option<AgentRun>,
    /// Files the agent changed.
    pub changed: Vec<String>,
    /// The candidate's validation (hymes-eval's report against the current program), when it
    /// built.
    pub candidate: Option<Evaluation>,
    pub kept: bool,
    /// Why it was kept or rejected, in a sentence.
    pub reason: String,
    /// Its artifact, when kept.
    pub artifact: Option<String>,
    /// When the candidate did not build: the end of the build's output (the compiler's errors),
    /// bounded, for the next round's digest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub build_log: Option<String>,
    pub seconds: f64,
}

/// The held-out evaluation on evaluation seeds: the first and the last kept program.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Heldout {
    /// The last kept program's digest.
    pub program: String,
    pub seed: u64,
    pub episodes: u32,
    pub initial: Evaluation,
    pub last: Evaluation,
}

/// The whole state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct State {
    pub format: u32,
    pub fingerprint: Fingerprint,
    pub initial: Kept,
    pub current: Kept,
    /// Finished rounds, in order.
    pub rounds: Vec<Round>,
    pub heldout: Option<Heldout>,
}

impl State {
    /// The state in `out`, if a run left one; an unreadable one is an error naming the file.
    pub fn load(out: &Path) -> Result<Option<State>, LearnError> {
        let path = out.join(STATE_FILE);
        if !path.exists() {
            return Ok(None);
        }
        let text = crate::error::read_to_string(&path)?;
        let bad = |reason: String| LearnError::State {
            path: path.clone(),
            reason,
        };
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
        match value.get("format").and_then(serde_json::Value::as_u64) {
            Some(f) if f == u64::from(STATE_FORMAT) => {}
            other => {
                return Err(bad(format!(
                    "format {other:?}, this hymes reads {STATE_FORMAT}: use a new --out"
                )));
            }
        }
        serde_json::from_value(value)
            .map(Some)
            .map_err(|e| bad(format!("not a hymes learn state: {e}")))
    }

    /// Write it to `out` atomically.
    pub fn save(&self, out: &Path) -> Result<(), LearnError> {
        let text = serde_json::to_string_pretty(self).map_err(|e| LearnError::State {
            path: out.join(STATE_FILE),
            reason: e.to_string(),
        })?;
        crate::error::write_atomic(&out.join(STATE_FILE), text + "\n")
    }

    /// The last finished round (0 when none).
    pub fn finished(&self) -> u32 {
        self.rounds.last().map_or(0, |r| r.round)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unreadable_states_name_the_file_and_the_problem() {
        let dir = std::env::temp_dir().join(format!("hymes-learn-state-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        assert!(State::load(&dir).unwrap().is_none());
        for (text, expected) in [
            ("{", "not JSON"),
            ("{\"format\": 9}", "format Some(9)"),
            ("{\"format\": 2}", "not a hymes learn state"),
        ] {
            std::fs::write(dir.join(STATE_FILE), text).unwrap();
            let e = State::load(&dir).unwrap_err().to_string();
            assert!(e.contains(STATE_FILE) && e.contains(expected), "{e}");
        }
    }

    #[test]
    fn fingerprints_name_the_first_difference() {
        let a = Fingerprint {
            program: "p".into(),
            tasks: vec!["t".into()],
            seed: 10000,
            episodes: 4,
            actor: "expert".into(),
            agent: "sh a".into(),
            margin: 0.05,
        };
        assert_eq!(a.difference(&a), None);
        let b = Fingerprint {
            seed: 10010,
            ..a.clone()
        };
        assert_eq!(a.difference(&b), Some("seed"));
    }
}
