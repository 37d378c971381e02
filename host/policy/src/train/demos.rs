//! Demonstrations for training: `demos.json` in a folder (see POLICY_FORMAT.md, "Training data").
//! Each episode is a sequence of (observation, action) pairs; training cuts a chunk of `horizon`
//! actions at every step, repeating the last action past the episode's end.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::policy::{ActionSpace, Gripper};

/// The file a demonstrations folder holds.
pub const DEMOS_FILE: &str = "demos.json";
/// The format this crate reads.
pub const DEMOS_FORMAT: &str = "hymes-demos/1";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Demos {
    pub format: String,
    pub action_space: ActionSpace,
    pub action_dim: usize,
    pub observation_dim: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delta_scale_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper: Option<Gripper>,
    pub episodes: Vec<Episode>,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Episode {
    pub observations: Vec<Vec<f64>>,
    pub actions: Vec<Vec<f64>>,
    /// The task instruction the episode was demonstrated under (language-conditioned training).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instruction: Option<String>,
    /// Per step, the sub-instruction of the stage then active ("" where there is none); empty
    /// when the episode has no stage labels.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sub_instructions: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum DemosError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
}

/// One training example: an observation and the chunk of actions that followed it.
#[derive(Debug, Clone, PartialEq)]
pub struct Example {
    pub observation: Vec<f64>,
    /// horizon x action_dim, row-major.
    pub chunk: Vec<f64>,
    /// Which episode and step it was cut at (for its instruction and sub-instruction).
    pub episode: usize,
    pub step: usize,
}

impl Demos {
    /// Reads and checks `<dir>/demos.json`.
    pub fn load(dir: &Path) -> Result<Self, DemosError> {
        let path = dir.join(DEMOS_FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| DemosError::Io {
            path: path.clone(),
            source,
        })?;
        let demos: Demos = serde_json::from_str(&text).map_err(|e| DemosError::Parse {
            path: path.clone(),
            message: e.to_string(),
        })?;
        demos
            .validate()
            .map_err(|reason| DemosError::Invalid { path, reason })?;
        Ok(demos)
    }

    /// Writes `<dir>/demos.json`.
    pub fn save(&self, dir: &Path) -> Result<(), DemosError> {
        let path = dir.join(DEMOS_FILE);
        let io = |source| DemosError::Io {
            path: path.clone(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(io)?;
        let text = serde_json::to_string(self).map_err(|e| DemosError::Parse {
            path: path.clone(),
            message: e.to_string(),
        })?;
        std::fs::write(&path, text).map_err(io)
    }

    /// Checks sizes and numbers.
    pub fn validate(&self) -> Result<(), String> {
        if self.format != DEMOS_FORMAT {
            return Err(format!(
                "format is `{}`, this hymes reads `{DEMOS_FORMAT}`",
                self.format
            ));
        }
        if self.action_dim == 0 || self.observation_dim == 0 {
            return Err("action_dim and observation_dim must be positive".into());
        }
        if self.episodes.iter().all(|e| e.actions.is_empty()) {
            return Err("no episode has any action".into());
        }
        for (i, e) in self.episodes.iter().enumerate() {
            if e.observations.len() != e.actions.len() {
                return Err(format!(
                    "episode {i}: {} observations but {} actions",
                    e.observations.len(),
                    e.actions.len()
                ));
            }
            for (t, (o, a)) in e.observations.iter().zip(&e.actions).enumerate() {
                if o.len() != self.observation_dim || a.len() != self.action_dim {
                    return Err(format!(
                        "episode {i} step {t}: observation has {} numbers, action {}",
                        o.len(),
                        a.len()
                    ));
                }
                if o.iter().chain(a).any(|v| !v.is_finite()) {
                    return Err(format!("episode {i} step {t}: a number is not finite"));
                }
            }
            if !e.sub_instructions.is_empty() && e.sub_instructions.len() != e.actions.len() {
                return Err(format!(
                    "episode {i}: {} sub-instructions for {} steps",
                    e.sub_instructions.len(),
                    e.actions.len()
                ));
            }
        }
        Ok(())
    }

    /// Every (observation, next `horizon` actions) pair.
    pub fn examples(&self, horizon: usize) -> Vec<Example> {
        let mut out = Vec::new();
        for (i, e) in self.episodes.iter().enumerate() {
            let n = e.actions.len();
            for t in 0..n {
                let chunk = (0..horizon)
                    .flat_map(|k| e.actions[(t + k).min(n - 1)].iter().copied())
                    .collect();
                out.push(Example {
                    observation: e.observations[t].clone(),
                    chunk,
                    episode: i,
                    step: t,
                });
            }
        }
        out
    }
}
