//! `policy.toml`: what a policy folder declares about its graphs (see POLICY_FORMAT.md).

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::adapter::{ActionAdapter, EeAbsolute, EeDelta, GripperChannel};
use crate::field::TimeConvention;
use crate::normalization::Normalization;

/// The manifest's file name inside a policy folder.
pub const MANIFEST_FILE: &str = "policy.toml";
/// The only format this crate reads.
pub const FORMAT: &str = "hymes-policy/1";

/// A parsed, validated `policy.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`FORMAT`].
    pub format: String,
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub actions: Actions,
    pub sampling: Sampling,
    pub observation: Observation,
    pub normalization: Stats,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoder: Option<EncoderGraph>,
    /// Optional: the policy is conditioned on the instruction as words, through the encoder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub language: Option<Language>,
    pub velocity: VelocityGraph,
}

/// The action space.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActionSpace {
    /// End-effector position deltas in columns 0..3, `delta_scale_m` metres per unit.
    EeDelta,
    /// Absolute end-effector positions in columns 0..3, metres.
    EeAbsolute,
    /// SO-101 joint positions in columns 0..5, radians.
    JointPositions,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Actions {
    pub space: ActionSpace,
    pub horizon: usize,
    pub dim: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delta_scale_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper: Option<Gripper>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gripper {
    pub index: usize,
    pub closed: f64,
    pub open: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sampling {
    pub steps: usize,
    pub time_convention: TimeConvention,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Observation {
    /// Length of the flat observation vector.
    pub dim: usize,
}

/// Normalisation statistics: the graphs see (value - mean) / std.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stats {
    pub action_mean: Vec<f64>,
    pub action_std: Vec<f64>,
    pub observation_mean: Vec<f64>,
    pub observation_std: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderGraph {
    pub file: String,
    pub sha256: String,
    /// Input: the normalised observation, f32 [batch, observation.dim].
    pub input: String,
    /// Output: f32 [batch, context_dim].
    pub output: String,
    pub context_dim: usize,
}

/// The instruction as words: the vocabulary file and the encoder input that takes the token ids
/// (see [`crate::language`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Language {
    /// The vocabulary file, one token a line (`<pad>`, `<unk>`, then the words).
    pub vocabulary: String,
    pub sha256: String,
    /// Token ids per instruction (padded with 0, cut there).
    pub max_tokens: usize,
    /// The encoder input that takes them: int64 [batch, max_tokens].
    pub input: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VelocityGraph {
    pub file: String,
    pub sha256: String,
    /// f32 [batch, horizon, dim].
    pub x: String,
    /// f32 [batch, 1].
    pub time: String,
    /// f32 [batch, context_dim].
    pub context: String,
    /// f32 [batch, horizon, dim].
    pub output: String,
}

/// What is wrong with a policy folder's manifest or files.
#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: format is `{found}`, this hymes reads `{FORMAT}`")]
    Format { path: PathBuf, found: String },
    #[error("{path}: {field}: {reason}")]
    Invalid {
        path: PathBuf,
        field: String,
        reason: String,
    },
    #[error("{file}: sha256 is {actual}, the manifest says {expected}")]
    Digest {
        file: PathBuf,
        expected: String,
        actual: String,
    },
}

impl Manifest {
    /// Reads and validates `<dir>/policy.toml`, then checks each graph's sha256.
    pub fn load(dir: &Path) -> Result<Self, ManifestError> {
        let path = dir.join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| ManifestError::Io {
            path: path.clone(),
            source,
        })?;
        let manifest = Self::parse(&text, &path)?;
        for (file, expected) in manifest.graphs() {
            let file = dir.join(file);
            let bytes = std::fs::read(&file).map_err(|source| ManifestError::Io {
                path: file.clone(),
                source,
            })?;
            let actual = sha256_hex(&bytes);
            if !actual.eq_ignore_ascii_case(expected) {
                return Err(ManifestError::Digest {
                    file,
                    expected: expected.to_string(),
                    actual,
                });
            }
        }
        Ok(manifest)
    }

    /// Parses and validates manifest text; `path` only names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ManifestError> {
        let manifest: Manifest = toml::from_str(text).map_err(|e| ManifestError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        manifest.validate(path)?;
        Ok(manifest)
    }

    /// The manifest as TOML text.
    pub fn to_toml(&self) -> String {
        // Serialising plain data with strings, numbers and arrays cannot fail.
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// (file, sha256) of each file the manifest pins: the graphs and the vocabulary.
    pub fn graphs(&self) -> Vec<(&str, &str)> {
        let mut out = vec![(self.velocity.file.as_str(), self.velocity.sha256.as_str())];
        if let Some(e) = &self.encoder {
            out.push((e.file.as_str(), e.sha256.as_str()));
        }
        if let Some(l) = &self.language {
            out.push((l.vocabulary.as_str(), l.sha256.as_str()));
        }
        out
    }

    /// Numbers per episode the velocity graph takes as context.
    pub fn context_dim(&self) -> usize {
        self.encoder
            .as_ref()
            .map_or(self.observation.dim, |e| e.context_dim)
    }

    pub fn action_normalization(&self) -> Normalization {
        Normalization {
            mean: self.normalization.action_mean.clone(),
            std: self.normalization.action_std.clone(),
        }
    }

    pub fn observation_normalization(&self) -> Normalization {
        Normalization {
            mean: self.normalization.observation_mean.clone(),
            std: self.normalization.observation_std.clone(),
        }
    }

    /// The adapter for this action space; `start` is the end effector at chunk start (ee-delta).
    /// Joint positions: [`crate::so101_adapter`].
    pub fn adapter(&self, start: Vector3<f64>) -> ActionAdapter {
        let gripper = self.actions.gripper.map(|g| GripperChannel {
            index: g.index,
            closed: g.closed,
            open: g.open,
        });
        match self.actions.space {
            ActionSpace::EeDelta => ActionAdapter::EeDelta(EeDelta {
                start,
                scale: self.actions.delta_scale_m.unwrap_or(0.01),
                gripper,
            }),
            ActionSpace::EeAbsolute => ActionAdapter::EeAbsolute(EeAbsolute { gripper }),
            ActionSpace::JointPositions => crate::so101::so101_adapter(),
        }
    }

    fn validate(&self, path: &Path) -> Result<(), ManifestError> {
        let bad = |field: &str, reason: String| ManifestError::Invalid {
            path: path.to_path_buf(),
            field: field.into(),
            reason,
        };
        if self.format != FORMAT {
            return Err(ManifestError::Format {
                path: path.to_path_buf(),
                found: self.format.clone(),
            });
        }
        let a = &self.actions;
        positive(a.horizon, 4096).map_err(|r| bad("actions.horizon", r))?;
        positive(a.dim, 1024).map_err(|r| bad("actions.dim", r))?;
        positive(self.sampling.steps, 1000).map_err(|r| bad("sampling.steps", r))?;
        positive(self.observation.dim, 1 << 20).map_err(|r| bad("observation.dim", r))?;
        let needed = match a.space {
            ActionSpace::EeDelta | ActionSpace::EeAbsolute => 3,
            ActionSpace::JointPositions => 5,
        };
        if a.dim < needed {
            return Err(bad(
                "actions.dim",
                format!(
                    "{:?} needs at least {needed} columns, got {}",
                    a.space, a.dim
                ),
            ));
        }
        if let Some(s) = a.delta_scale_m
            && !(s.is_finite() && s > 0.0)
        {
            return Err(bad(
                "actions.delta_scale_m",
                format!("must be finite and positive, got {s}"),
            ));
        }
        if let Some(g) = a.gripper {
            if g.index >= a.dim {
                return Err(bad(
                    "actions.gripper.index",
                    format!("{} is outside the {} action columns", g.index, a.dim),
                ));
            }
            if !(g.open.is_finite() && g.closed.is_finite() && g.open != g.closed) {
                return Err(bad(
                    "actions.gripper",
                    "open and closed must be finite and differ".into(),
                ));
            }
        }
        let n = &self.normalization;
        stats(&n.action_mean, &n.action_std, a.dim).map_err(|r| bad("normalization.action", r))?;
        stats(
            &n.observation_mean,
            &n.observation_std,
            self.observation.dim,
        )
        .map_err(|r| bad("normalization.observation", r))?;
        if let Some(e) = &self.encoder {
            positive(e.context_dim, 1 << 20).map_err(|r| bad("encoder.context_dim", r))?;
            graph_file(&e.file, &e.sha256).map_err(|r| bad("encoder", r))?;
        }
        if let Some(l) = &self.language {
            if self.encoder.is_none() {
                return Err(bad(
                    "language",
                    "needs an [encoder]: the token ids are an encoder input".into(),
                ));
            }
            positive(l.max_tokens, 4096).map_err(|r| bad("language.max_tokens", r))?;
            graph_file(&l.vocabulary, &l.sha256).map_err(|r| bad("language", r))?;
            if self.encoder.as_ref().is_some_and(|e| e.input == l.input) {
                return Err(bad(
                    "language.input",
                    format!("`{}` is already the encoder's observation input", l.input),
                ));
            }
        }
        graph_file(&self.velocity.file, &self.velocity.sha256).map_err(|r| bad("velocity", r))
    }
}

fn positive(value: usize, max: usize) -> Result<(), String> {
    if (1..=max).contains(&value) {
        Ok(())
    } else {
        Err(format!("must be in 1..={max}, got {value}"))
    }
}

fn stats(mean: &[f64], std: &[f64], dim: usize) -> Result<(), String> {
    if mean.len() != dim || std.len() != dim {
        return Err(format!(
            "mean and std need {dim} numbers each, got {} and {}",
            mean.len(),
            std.len()
        ));
    }
    if mean.iter().any(|m| !m.is_finite()) || std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return Err("means must be finite and stds finite and positive".into());
    }
    Ok(())
}

/// A graph file must be a plain name inside the folder, with a 64-digit hex sha256.
fn graph_file(file: &str, sha256: &str) -> Result<(), String> {
    let plain = !file.is_empty()
        && Path::new(file).components().count() == 1
        && matches!(
            Path::new(file).components().next(),
            Some(std::path::Component::Normal(_))
        );
    if !plain {
        return Err(format!(
            "file `{file}` must be a file name inside the policy folder"
        ));
    }
    if sha256.len() != 64 || !sha256.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!("sha256 `{sha256}` is not 64 hex digits"));
    }
    Ok(())
}

/// Lower-case hex sha256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[cfg(test)]
mod tests;
