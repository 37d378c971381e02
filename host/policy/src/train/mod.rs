//! Training in weight space: fit the velocity field with the flow-matching objective (eq. 2),
//! seeded and reproducible, then export ONNX and write a policy folder.
//!
//! Each step draws a batch of (observation, chunk) examples, noise eps ~ N(0, I) and a time
//! tau ~ U(0, 1), forms the noisy chunk by the policy's time convention and regresses the
//! network on the convention's target velocity (paper: x = (1 - tau) eps + tau a, v* = a - eps).
//! All randomness comes from one seeded [`Rng`]; AdamW on the CPU.

pub mod demos;
pub mod language;
mod mlp;
mod onnx;
mod onnx_proto;
mod plot;

use std::path::Path;

use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};

pub use demos::{DEMOS_FILE, DEMOS_FORMAT, Demos, DemosError, Example};
pub use language::{Embedding, LanguageConfig, VOCABULARY_FILE, export_encoder};
pub use mlp::{Layer, Mlp, MlpShape};
pub use onnx::export_velocity;

use crate::field::TimeConvention;
use crate::normalization::Normalization;
use crate::policy::{
    Actions, EncoderGraph, FORMAT, Language, Manifest, Observation, Sampling, Stats, VelocityGraph,
    sha256_hex,
};
use crate::rng::Rng;

/// Training settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainConfig {
    pub seed: u64,
    pub steps: usize,
    pub batch: usize,
    pub learning_rate: f64,
    pub horizon: usize,
    pub hidden: usize,
    pub layers: usize,
    pub frequencies: usize,
    /// Euler steps the policy asks for at inference.
    pub sampling_steps: usize,
    pub time_convention: TimeConvention,
    /// Show a progress bar on the terminal.
    pub progress: bool,
    /// Condition on the instruction as words (an embedding table trained jointly).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub language: Option<LanguageConfig>,
    /// Export an exponential moving average of the weights instead of the last step's, with this
    /// decay per step (0.999 averages about the last thousand steps; ramped in as
    /// `min(decay, (1 + step) / (10 + step))` so the first steps do not weigh the initial weights).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ema_decay: Option<f64>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            steps: 3000,
            batch: 128,
            learning_rate: 2e-3,
            horizon: 8,
            hidden: 128,
            layers: 3,
            frequencies: 6,
            sampling_steps: 10,
            time_convention: TimeConvention::NoiseAtZero,
            progress: false,
            language: None,
            ema_decay: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Demos(#[from] DemosError),
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("bad training setting: {0}")]
    Config(String),
    #[error("cannot write {path}: {message}")]
    Write {
        path: std::path::PathBuf,
        message: String,
    },
}

/// A trained network and what it was trained on.
#[derive(Debug)]
pub struct Trained {
    pub mlp: Mlp,
    /// The instruction's embedding, when trained with language.
    pub embedding: Option<Embedding>,
    pub losses: Vec<f32>,
    pub actions: Normalization,
    pub observations: Normalization,
    pub config: TrainConfig,
}

/// Per-dimension mean and std (std floored so constant dimensions stay finite).
fn statistics(rows: impl Iterator<Item = Vec<f64>>, dim: usize) -> Normalization {
    let rows: Vec<Vec<f64>> = rows.collect();
    let n = rows.len().max(1) as f64;
    let mut mean = vec![0.0; dim];
    for r in &rows {
        for (m, v) in mean.iter_mut().zip(r) {
            *m += v / n;
        }
    }
    let mut var = vec![0.0; dim];
    for r in &rows {
        for ((s, v), m) in var.iter_mut().zip(r).zip(&mean) {
            *s += (v - m) * (v - m) / n;
        }
    }
    Normalization {
        mean,
        std: var.into_iter().map(|v| v.sqrt().max(1e-3)).collect(),
    }
}

/// An episode's task-instruction token ids and, per step, its sub-instruction's (if any).
type Labels = (Vec<i64>, Vec<Option<Vec<i64>>>);

/// Fits a velocity field to `demos`.
pub fn train(demos: &Demos, config: &TrainConfig) -> Result<Trained, TrainError> {
    if config.steps == 0 || config.batch == 0 || config.horizon == 0 || config.sampling_steps == 0 {
        return Err(TrainError::Config(
            "steps, batch, horizon and sampling_steps must be positive".into(),
        ));
    }
    if let Some(decay) = config.ema_decay
        && !(0.0..1.0).contains(&decay)
    {
        return Err(TrainError::Config(format!(
            "ema_decay must be in [0, 1), not {decay}"
        )));
    }
    demos.validate().map_err(TrainError::Config)?;
    let examples = demos.examples(config.horizon);
    let (h, d, o) = (config.horizon, demos.action_dim, demos.observation_dim);
    let actions = statistics(
        demos
            .episodes
            .iter()
            .flat_map(|e| e.actions.iter().cloned()),
        d,
    );
    let observations = statistics(
        demos
            .episodes
            .iter()
            .flat_map(|e| e.observations.iter().cloned()),
        o,
    );
    let xs: Vec<Vec<f32>> = examples
        .iter()
        .map(|e| actions.normalize(&e.chunk))
        .collect();
    let cs: Vec<Vec<f32>> = examples
        .iter()
        .map(|e| observations.normalize(&e.observation))
        .collect();

    let mut rng = Rng::new(config.seed);
    let mut language = match &config.language {
        Some(l) => {
            let vocabulary = l.check().map_err(TrainError::Config)?;
            Some((
                Embedding::new(vocabulary, l.max_tokens, l.embedding_dim)?,
                l,
            ))
        }
        None => None,
    };
    // Token ids of each episode's instruction and of each step's sub-instruction.
    let labels: Vec<Labels> = match &language {
        Some((embedding, _)) => demos
            .episodes
            .iter()
            .map(|e| {
                let task = embedding.encode(e.instruction.as_deref().unwrap_or(""));
                let mut cache: Vec<(&str, Vec<i64>)> = Vec::new();
                let steps = e
                    .sub_instructions
                    .iter()
                    .map(|text| {
                        if text.is_empty() {
                            return None;
                        }
                        if let Some((_, ids)) = cache.iter().find(|(t, _)| t == text) {
                            return Some(ids.clone());
                        }
                        let ids = embedding.encode(text);
                        cache.push((text, ids.clone()));
                        Some(ids)
                    })
                    .collect();
                (task, steps)
            })
            .collect(),
        None => Vec::new(),
    };
    let words = language.as_ref().map_or(0, |(e, _)| e.dim());
    let vocabulary = language.as_ref().map_or(0, |(e, _)| e.vocabulary.len());
    let shape = MlpShape {
        horizon: h,
        action_dim: d,
        context_dim: o + words,
        frequencies: config.frequencies,
        hidden: config.hidden,
        layers: config.layers,
    };
    let mlp = Mlp::new(shape, &mut rng)?;
    let params = ParamsAdamW {
        lr: config.learning_rate,
        weight_decay: 0.0,
        ..Default::default()
    };
    let mut vars = mlp.vars();
    if let Some((embedding, _)) = &language {
        vars.push(embedding.table.clone());
    }
    let mut ema = match config.ema_decay {
        Some(decay) => Some(Ema::new(&vars, decay)?),
        None => None,
    };
    let mut opt = AdamW::new(vars.clone(), params)?;
    let bar = if config.progress {
        indicatif::ProgressBar::new(config.steps as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} loss {msg} (eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let (n, b, dev) = (h * d, config.batch, Device::Cpu);
    let mut losses = Vec::with_capacity(config.steps);
    let (mut x, mut target, mut ctx, mut tau, mut bags) = (
        vec![0f32; b * n],
        vec![0f32; b * n],
        vec![0f32; b * o],
        vec![0f32; b],
        vec![0f32; b * vocabulary],
    );
    for step in 0..config.steps {
        bags.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..b {
            let k = rng.below(examples.len());
            let t = rng.uniform() as f32;
            tau[i] = t;
            ctx[i * o..(i + 1) * o].copy_from_slice(&cs[k]);
            for j in 0..n {
                let eps = rng.normal() as f32;
                x[i * n + j] = config.time_convention.interpolate(t, eps, xs[k][j]);
                target[i * n + j] = config.time_convention.target(eps, xs[k][j]);
            }
            if let Some((embedding, l)) = &mut language {
                let ex = &examples[k];
                let (task, steps) = &labels[ex.episode];
                let stage = steps.get(ex.step).and_then(Option::as_ref);
                let ids = match stage {
                    Some(ids) if rng.uniform() < l.stage_label_share => {
                        // the label a judge that switches late gives (the step's own without one)
                        let earlier = language::label_step(ex.step, l.stage_label_lag, &mut rng);
                        steps.get(earlier).and_then(Option::as_ref).unwrap_or(ids)
                    }
                    _ => task,
                };
                embedding.bag(
                    ids,
                    l,
                    &mut rng,
                    &mut bags[i * vocabulary..(i + 1) * vocabulary],
                );
            }
        }
        let mut context = Tensor::from_slice(&ctx, (b, o), &dev)?;
        if let Some((embedding, _)) = &language {
            context = Tensor::cat(&[&context, &embedding.pool(&bags, b)?], 1)?;
        }
        let v = mlp.forward(
            &Tensor::from_slice(&x, (b, n), &dev)?,
            &Tensor::from_slice(&tau, (b, 1), &dev)?,
            &context,
        )?;
        let loss = (v - Tensor::from_slice(&target, (b, n), &dev)?)?
            .sqr()?
            .mean_all()?;
        opt.backward_step(&loss)?;
        if let Some(ema) = &mut ema {
            ema.update(&vars, step)?;
        }
        let value = loss.to_scalar::<f32>()?;
        losses.push(value);
        if step % 25 == 0 {
            bar.set_message(format!("{value:.4}"));
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    if let Some(ema) = &ema {
        ema.store(&vars)?;
    }
    Ok(Trained {
        mlp,
        embedding: language.map(|(e, _)| e),
        losses,
        actions,
        observations,
        config: config.clone(),
    })
}

/// An exponential moving average of the trained variables (the shadow weights diffusion and flow
/// policies are usually evaluated with: less of the last steps' noise than the final weights).
struct Ema {
    decay: f64,
    shadow: Vec<Tensor>,
}

impl Ema {
    fn new(vars: &[candle_core::Var], decay: f64) -> candle_core::Result<Self> {
        let shadow = vars
            .iter()
            .map(|v| v.as_tensor().copy())
            .collect::<candle_core::Result<_>>()?;
        Ok(Self { decay, shadow })
    }

    /// After optimiser step `step` (0-based).
    fn update(&mut self, vars: &[candle_core::Var], step: usize) -> candle_core::Result<()> {
        let ramp = (1.0 + step as f64) / (10.0 + step as f64);
        let d = self.decay.min(ramp);
        for (s, v) in self.shadow.iter_mut().zip(vars) {
            *s = ((&*s * d)? + (v.as_tensor() * (1.0 - d))?)?.detach();
        }
        Ok(())
    }

    /// Puts the averaged weights into the variables.
    fn store(&self, vars: &[candle_core::Var]) -> candle_core::Result<()> {
        for (s, v) in self.shadow.iter().zip(vars) {
            v.set(s)?;
        }
        Ok(())
    }
}

/// File names a trained policy folder holds.
pub const VELOCITY_FILE: &str = "velocity.onnx";
pub const ENCODER_FILE: &str = "encoder.onnx";
pub const LOSS_FILE: &str = "loss.svg";
pub const TRAIN_FILE: &str = "train.json";

/// Writes the policy folder: `velocity.onnx`, `policy.toml`, `loss.svg` and `train.json` (the
/// settings that reproduce it); with language also `encoder.onnx` and `vocab.txt`.
pub fn write_policy(
    trained: &Trained,
    demos: &Demos,
    name: &str,
    dir: &Path,
) -> Result<Manifest, TrainError> {
    let write = |path: &Path, bytes: &[u8]| {
        std::fs::write(path, bytes).map_err(|e| TrainError::Write {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    };
    std::fs::create_dir_all(dir).map_err(|e| TrainError::Write {
        path: dir.to_path_buf(),
        message: e.to_string(),
    })?;
    let graph = export_velocity(&trained.mlp)?;
    write(&dir.join(VELOCITY_FILE), &graph)?;
    let (encoder, language) = match &trained.embedding {
        Some(embedding) => {
            let encoder = export_encoder(embedding, demos.observation_dim, onnx::CONTEXT)?;
            write(&dir.join(ENCODER_FILE), &encoder)?;
            let vocabulary = embedding.vocabulary.to_text();
            write(&dir.join(VOCABULARY_FILE), vocabulary.as_bytes())?;
            (
                Some(EncoderGraph {
                    file: ENCODER_FILE.into(),
                    sha256: sha256_hex(&encoder),
                    input: language::OBSERVATION.into(),
                    output: onnx::CONTEXT.into(),
                    context_dim: demos.observation_dim + embedding.dim(),
                }),
                Some(Language {
                    vocabulary: VOCABULARY_FILE.into(),
                    sha256: sha256_hex(vocabulary.as_bytes()),
                    max_tokens: embedding.max_tokens,
                    input: language::TOKENS.into(),
                }),
            )
        }
        None => (None, None),
    };
    let manifest = Manifest {
        format: FORMAT.into(),
        name: name.into(),
        description: format!(
            "MLP velocity field trained by hymes train: {} steps, seed {}",
            trained.config.steps, trained.config.seed
        ),
        actions: Actions {
            space: demos.action_space,
            horizon: trained.config.horizon,
            dim: demos.action_dim,
            delta_scale_m: demos.delta_scale_m,
            gripper: demos.gripper,
        },
        sampling: Sampling {
            steps: trained.config.sampling_steps,
            time_convention: trained.config.time_convention,
        },
        observation: Observation {
            dim: demos.observation_dim,
        },
        normalization: Stats {
            action_mean: trained.actions.mean.clone(),
            action_std: trained.actions.std.clone(),
            observation_mean: trained.observations.mean.clone(),
            observation_std: trained.observations.std.clone(),
        },
        encoder,
        language,
        velocity: VelocityGraph {
            file: VELOCITY_FILE.into(),
            sha256: sha256_hex(&graph),
            x: onnx::X.into(),
            time: onnx::TIME.into(),
            context: onnx::CONTEXT.into(),
            output: onnx::VELOCITY.into(),
        },
    };
    write(
        &dir.join(crate::policy::MANIFEST_FILE),
        manifest.to_toml().as_bytes(),
    )?;
    let config = serde_json::to_string_pretty(&trained.config).unwrap_or_default();
    write(&dir.join(TRAIN_FILE), config.as_bytes())?;
    plot::loss_curve(&trained.losses, &dir.join(LOSS_FILE)).map_err(|message| {
        TrainError::Write {
            path: dir.join(LOSS_FILE),
            message,
        }
    })?;
    Ok(manifest)
}

#[cfg(test)]
mod tests;
