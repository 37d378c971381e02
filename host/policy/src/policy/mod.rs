//! A policy folder on disk (`policy.toml` plus ONNX graphs, POLICY_FORMAT.md) loaded into
//! ONNX Runtime: the optional encoder runs once per chunk, the velocity graph once per
//! integration step, batched over episodes.

mod graph;
mod manifest;
mod runtime;

use std::path::{Path, PathBuf};

pub use graph::{Graph, GraphError, Port};
pub use manifest::{
    ActionSpace, Actions, EncoderGraph, FORMAT, Gripper, MANIFEST_FILE, Manifest, ManifestError,
    Observation, Sampling, Stats, VelocityGraph, sha256_hex,
};
pub use runtime::{ORT_VERSION, RuntimeError, SETUP_RELATIVE_PATH, environment, locate_library};

use crate::field::{FieldError, VelocityField, check_shapes};

/// Why a policy could not be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error(transparent)]
    Manifest(#[from] ManifestError),
    #[error(transparent)]
    Graph(#[from] GraphError),
    #[error("observations: expected a multiple of {dim} numbers, got {got}")]
    Observation { dim: usize, got: usize },
}

/// A loaded policy: its manifest and its graphs in ONNX Runtime sessions.
#[derive(Debug)]
pub struct Policy {
    pub dir: PathBuf,
    pub manifest: Manifest,
    encoder: Option<Graph>,
    velocity: Graph,
}

impl Policy {
    /// Loads `dir/policy.toml`, checks the graphs' digests, opens them and checks their inputs.
    pub fn load(dir: &Path) -> Result<Self, PolicyError> {
        let manifest = Manifest::load(dir)?;
        let (h, d) = (manifest.actions.horizon as i64, manifest.actions.dim as i64);
        let c = manifest.context_dim() as i64;
        let encoder = match &manifest.encoder {
            Some(e) => Some(Graph::load(
                &dir.join(&e.file),
                &[Port {
                    name: &e.input,
                    shape: vec![-1, manifest.observation.dim as i64],
                }],
                &[Port {
                    name: &e.output,
                    shape: vec![-1, c],
                }],
            )?),
            None => None,
        };
        let v = &manifest.velocity;
        let velocity = Graph::load(
            &dir.join(&v.file),
            &[
                Port {
                    name: &v.x,
                    shape: vec![-1, h, d],
                },
                Port {
                    name: &v.time,
                    shape: vec![-1, 1],
                },
                Port {
                    name: &v.context,
                    shape: vec![-1, c],
                },
            ],
            &[Port {
                name: &v.output,
                shape: vec![-1, h, d],
            }],
        )?;
        Ok(Self {
            dir: dir.to_path_buf(),
            manifest,
            encoder,
            velocity,
        })
    }

    /// The context of each episode from its raw observation (batch x observation.dim): the
    /// observation is normalised, then encoded when the policy has an encoder.
    pub fn encode(&mut self, observations: &[f64]) -> Result<Vec<f32>, PolicyError> {
        let dim = self.manifest.observation.dim;
        if !observations.len().is_multiple_of(dim) {
            return Err(PolicyError::Observation {
                dim,
                got: observations.len(),
            });
        }
        let batch = observations.len() / dim;
        let normalized = self
            .manifest
            .observation_normalization()
            .normalize(observations);
        let Some(encoder) = &mut self.encoder else {
            return Ok(normalized);
        };
        let e = self
            .manifest
            .encoder
            .as_ref()
            .map_or((String::new(), String::new()), |e| {
                (e.input.clone(), e.output.clone())
            });
        let mut out = vec![0.0; batch * self.manifest.context_dim()];
        encoder.run(
            &[(&e.0, vec![batch as i64, dim as i64], &normalized)],
            &e.1,
            &mut out,
        )?;
        Ok(out)
    }
}

impl VelocityField for Policy {
    fn horizon(&self) -> usize {
        self.manifest.actions.horizon
    }

    fn action_dim(&self) -> usize {
        self.manifest.actions.dim
    }

    fn context_dim(&self) -> usize {
        self.manifest.context_dim()
    }

    fn velocity(
        &mut self,
        x: &[f32],
        time: &[f32],
        context: &[f32],
        out: &mut [f32],
    ) -> Result<(), FieldError> {
        let batch = check_shapes(self, x, time, context, out)? as i64;
        let (h, d, c) = (
            self.horizon() as i64,
            self.action_dim() as i64,
            self.context_dim() as i64,
        );
        let v = &self.manifest.velocity;
        self.velocity
            .run(
                &[
                    (&v.x, vec![batch, h, d], x),
                    (&v.time, vec![batch, 1], time),
                    (&v.context, vec![batch, c], context),
                ],
                &v.output,
                out,
            )
            .map_err(|e| FieldError::Backend(e.to_string()))
    }
}
