//! A policy folder on disk (`policy.toml` plus ONNX graphs, POLICY_FORMAT.md) loaded into
//! ONNX Runtime: the optional encoder runs once per chunk, the velocity graph once per
//! integration step, batched over episodes.

mod graph;
mod manifest;
mod runtime;

use std::path::{Path, PathBuf};

pub use graph::{Data, Element, Graph, GraphError, Port};
pub use manifest::{
    ActionSpace, Actions, EncoderGraph, FORMAT, Gripper, Language, MANIFEST_FILE, Manifest,
    ManifestError, Observation, Sampling, Stats, VelocityGraph, sha256_hex,
};
pub use runtime::{ORT_VERSION, RuntimeError, SETUP_RELATIVE_PATH, environment, locate_library};

use crate::field::{FieldError, VelocityField, check_shapes};
use crate::language::{Vocabulary, VocabularyError};

/// Why a policy could not be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error(transparent)]
    Manifest(#[from] ManifestError),
    #[error(transparent)]
    Graph(#[from] GraphError),
    #[error("observations: expected a multiple of {dim} numbers, got {got}")]
    Observation { dim: usize, got: usize },
    #[error("{file}: not a vocabulary: {source}")]
    Vocabulary {
        file: PathBuf,
        #[source]
        source: VocabularyError,
    },
    #[error("{file}: cannot read the vocabulary: {message}")]
    VocabularyFile { file: PathBuf, message: String },
    #[error("instructions: {batch} episodes need {batch} instructions, got {got}")]
    Instructions { batch: usize, got: usize },
}

/// A loaded policy: its manifest and its graphs in ONNX Runtime sessions.
#[derive(Debug)]
pub struct Policy {
    pub dir: PathBuf,
    pub manifest: Manifest,
    encoder: Option<Graph>,
    vocabulary: Option<Vocabulary>,
    velocity: Graph,
}

impl Policy {
    /// Loads `dir/policy.toml`, checks the graphs' digests, opens them and checks their inputs.
    pub fn load(dir: &Path) -> Result<Self, PolicyError> {
        let manifest = Manifest::load(dir)?;
        let (h, d) = (manifest.actions.horizon as i64, manifest.actions.dim as i64);
        let c = manifest.context_dim() as i64;
        let vocabulary = match &manifest.language {
            Some(l) => {
                let file = dir.join(&l.vocabulary);
                let text =
                    std::fs::read_to_string(&file).map_err(|e| PolicyError::VocabularyFile {
                        file: file.clone(),
                        message: e.to_string(),
                    })?;
                Some(
                    Vocabulary::parse(&text)
                        .map_err(|source| PolicyError::Vocabulary { file, source })?,
                )
            }
            None => None,
        };
        let encoder = match &manifest.encoder {
            Some(e) => {
                let mut inputs = vec![Port::f32(
                    &e.input,
                    vec![-1, manifest.observation.dim as i64],
                )];
                if let Some(l) = &manifest.language {
                    inputs.push(Port::i64(&l.input, vec![-1, l.max_tokens as i64]));
                }
                Some(Graph::load(
                    &dir.join(&e.file),
                    &inputs,
                    &[Port::f32(&e.output, vec![-1, c])],
                )?)
            }
            None => None,
        };
        let v = &manifest.velocity;
        let velocity = Graph::load(
            &dir.join(&v.file),
            &[
                Port::f32(&v.x, vec![-1, h, d]),
                Port::f32(&v.time, vec![-1, 1]),
                Port::f32(&v.context, vec![-1, c]),
            ],
            &[Port::f32(&v.output, vec![-1, h, d])],
        )?;
        Ok(Self {
            dir: dir.to_path_buf(),
            manifest,
            encoder,
            vocabulary,
            velocity,
        })
    }

    /// The vocabulary of a language-conditioned policy (`[language]`), `None` otherwise.
    pub fn vocabulary(&self) -> Option<&Vocabulary> {
        self.vocabulary.as_ref()
    }

    /// Token ids of `instruction` as this policy's encoder takes them (`None` without language).
    pub fn tokens(&self, instruction: &str) -> Option<Vec<i64>> {
        let l = self.manifest.language.as_ref()?;
        Some(self.vocabulary.as_ref()?.encode(instruction, l.max_tokens))
    }

    /// The context of each episode from its raw observation (batch x observation.dim): the
    /// observation is normalised, then encoded when the policy has an encoder. A policy with
    /// `[language]` gets empty instructions here; give it words with
    /// [`encode_instructed`](Self::encode_instructed).
    pub fn encode(&mut self, observations: &[f64]) -> Result<Vec<f32>, PolicyError> {
        let batch = observations.len() / self.manifest.observation.dim;
        self.encode_instructed(observations, &vec![""; batch])
    }

    /// [`encode`](Self::encode) with each episode's instruction (one per observation row), which
    /// a policy with `[language]` tokenizes and its encoder embeds; other policies ignore it.
    pub fn encode_instructed(
        &mut self,
        observations: &[f64],
        instructions: &[&str],
    ) -> Result<Vec<f32>, PolicyError> {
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
        let mut inputs = vec![(
            e.0.as_str(),
            vec![batch as i64, dim as i64],
            Data::F32(&normalized),
        )];
        let tokens: Vec<i64>;
        if let (Some(l), Some(vocabulary)) = (&self.manifest.language, &self.vocabulary) {
            if instructions.len() != batch {
                return Err(PolicyError::Instructions {
                    batch,
                    got: instructions.len(),
                });
            }
            tokens = instructions
                .iter()
                .flat_map(|text| vocabulary.encode(text, l.max_tokens))
                .collect();
            inputs.push((
                l.input.as_str(),
                vec![batch as i64, l.max_tokens as i64],
                Data::I64(&tokens),
            ));
        }
        let mut out = vec![0.0; batch * self.manifest.context_dim()];
        encoder.run(&inputs, &e.1, &mut out)?;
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
                    (&v.x, vec![batch, h, d], Data::F32(x)),
                    (&v.time, vec![batch, 1], Data::F32(time)),
                    (&v.context, vec![batch, c], Data::F32(context)),
                ],
                &v.output,
                out,
            )
            .map_err(|e| FieldError::Backend(e.to_string()))
    }
}
