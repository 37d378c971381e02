//! `hymes train --demos <dir> --out <policy dir>`: fit the flow-matching velocity field on
//! demonstrations, export it to ONNX and write a policy folder with its manifest, loss curve and
//! the settings that reproduce it (host/policy/POLICY_FORMAT.md).
//!
//! `<dir>` holds either `demos.json` (the generic `hymes-demos/1` format) or the arena's
//! JSON-lines episodes (`*.jsonl`, as `hymes demos` writes them), read in file-name order.
//! `--demos` may repeat: the folders' episodes are used in the order given. `--config <file.toml>`
//! holds the same settings and the language ones (see [`ConfigFile`]); flags override it. Arena
//! episodes carry their task instruction and, per step, the active stage's name: a policy trained
//! with `[language]` is conditioned on one or the other, drawn per example.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use hymes_arena::demo::DemoReader;
use hymes_policy::Vocabulary;
use hymes_policy::policy::ActionSpace;
use hymes_policy::train::demos::Episode;
use hymes_policy::train::{
    DEMOS_FILE, DEMOS_FORMAT, Demos, LanguageConfig, TrainConfig, train, write_policy,
};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A TOML file of settings (demos, out, name, [train], [language]); flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Folder holding demos.json or arena episodes (*.jsonl); repeat to add folders, in order.
    #[arg(long)]
    demos: Vec<PathBuf>,
    /// Policy folder to write (created if missing).
    #[arg(long)]
    out: Option<PathBuf>,
    /// The policy's name in its manifest (default: the output folder's name).
    #[arg(long)]
    name: Option<String>,
    /// Seed of every random draw: the same seed and data give the same weights [default: 0].
    #[arg(long)]
    seed: Option<u64>,
    /// Optimiser steps [default: 3000].
    #[arg(long)]
    steps: Option<usize>,
    /// Examples per step [default: 128].
    #[arg(long)]
    batch: Option<usize>,
    /// Chunk steps the policy predicts [default: 8].
    #[arg(long)]
    horizon: Option<usize>,
    /// Width of the hidden layers [default: 128].
    #[arg(long)]
    hidden: Option<usize>,
    /// Number of hidden layers [default: 3].
    #[arg(long)]
    layers: Option<usize>,
    /// AdamW learning rate [default: 2e-3].
    #[arg(long)]
    learning_rate: Option<f64>,
    /// Euler steps at inference, written to the manifest [default: 10].
    #[arg(long)]
    sampling_steps: Option<usize>,
    /// Export an exponential moving average of the weights with this decay per step (e.g. 0.999)
    /// instead of the last step's weights [default: none].
    #[arg(long)]
    ema_decay: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// The `--config` file. Relative paths are relative to the current directory.
///
/// ```toml
/// name = "arena-policy"
/// out = "host/policy/assets/arena-policy"
/// demos = ["target/arena-policy-demos"]
///
/// [train]            # any TrainConfig number; missing ones take the defaults
/// seed = 0
/// steps = 40000
///
/// [language]         # optional: condition on the instruction as words
/// vocabulary = "arena"   # the arena's texts (hymes_arena::vocabulary_texts), or a vocab.txt file
/// max_tokens = 24
/// embedding_dim = 32
/// token_dropout = 0.05
/// number_dropout = 0.5
/// stage_label_share = 0.5
/// stage_label_lag = 20  # a stage label may be told up to 20 steps past its stage's end
/// ```
#[derive(Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigFile {
    name: Option<String>,
    out: Option<PathBuf>,
    #[serde(default)]
    demos: Vec<PathBuf>,
    #[serde(default)]
    train: TrainSection,
    language: Option<LanguageSection>,
}

#[derive(Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct TrainSection {
    seed: Option<u64>,
    steps: Option<usize>,
    batch: Option<usize>,
    learning_rate: Option<f64>,
    horizon: Option<usize>,
    hidden: Option<usize>,
    layers: Option<usize>,
    frequencies: Option<usize>,
    sampling_steps: Option<usize>,
    ema_decay: Option<f64>,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct LanguageSection {
    vocabulary: String,
    max_tokens: usize,
    embedding_dim: usize,
    #[serde(default)]
    token_dropout: f64,
    #[serde(default)]
    number_dropout: f64,
    #[serde(default = "half")]
    stage_label_share: f64,
    #[serde(default)]
    stage_label_lag: usize,
}

fn half() -> f64 {
    0.5
}

impl LanguageSection {
    fn config(&self) -> Result<LanguageConfig> {
        let vocabulary = if self.vocabulary == "arena" {
            let texts = hymes_arena::vocabulary_texts();
            Vocabulary::from_texts(texts.iter().map(String::as_str))?
        } else {
            let text = std::fs::read_to_string(&self.vocabulary)
                .with_context(|| format!("cannot read the vocabulary {}", self.vocabulary))?;
            Vocabulary::parse(&text)
                .with_context(|| format!("{} is not a vocabulary", self.vocabulary))?
        };
        let tokens = (0..vocabulary.len() as i64)
            .filter_map(|id| vocabulary.token(id).map(String::from))
            .collect();
        Ok(LanguageConfig {
            vocabulary: tokens,
            max_tokens: self.max_tokens,
            embedding_dim: self.embedding_dim,
            token_dropout: self.token_dropout,
            number_dropout: self.number_dropout,
            stage_label_share: self.stage_label_share,
            stage_label_lag: self.stage_label_lag,
        })
    }
}

pub fn run(args: Args) -> Result<ExitCode> {
    let file = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            toml::from_str::<ConfigFile>(&text)
                .with_context(|| format!("{} is not a training config", path.display()))?
        }
        None => ConfigFile::default(),
    };
    let dirs = if args.demos.is_empty() {
        file.demos.clone()
    } else {
        args.demos.clone()
    };
    let Some(out) = args.out.clone().or(file.out.clone()) else {
        bail!("no --out folder given (nor `out` in the config)")
    };
    let mut demos: Option<Demos> = None;
    for dir in &dirs {
        let more = load_demos(dir)
            .with_context(|| format!("cannot use the demonstrations in {}", dir.display()))?;
        match &mut demos {
            None => demos = Some(more),
            Some(d) => {
                if (d.action_space, d.action_dim, d.observation_dim)
                    != (more.action_space, more.action_dim, more.observation_dim)
                {
                    bail!(
                        "{}: its action space or sizes differ from the first folder's",
                        dir.display()
                    );
                }
                d.episodes.extend(more.episodes);
            }
        }
    }
    let Some(demos) = demos else {
        bail!("no --demos folder given (nor `demos` in the config)")
    };
    let d = TrainConfig::default();
    let t = &file.train;
    let config = TrainConfig {
        seed: args.seed.or(t.seed).unwrap_or(d.seed),
        steps: args.steps.or(t.steps).unwrap_or(3000),
        batch: args.batch.or(t.batch).unwrap_or(128),
        learning_rate: args.learning_rate.or(t.learning_rate).unwrap_or(2e-3),
        horizon: args.horizon.or(t.horizon).unwrap_or(d.horizon),
        hidden: args.hidden.or(t.hidden).unwrap_or(128),
        layers: args.layers.or(t.layers).unwrap_or(d.layers),
        frequencies: t.frequencies.unwrap_or(d.frequencies),
        sampling_steps: args
            .sampling_steps
            .or(t.sampling_steps)
            .unwrap_or(d.sampling_steps),
        progress: !args.quiet,
        ema_decay: args.ema_decay.or(t.ema_decay),
        language: file
            .language
            .as_ref()
            .map(LanguageSection::config)
            .transpose()?,
        ..d
    };
    let started = std::time::Instant::now();
    let trained = train(&demos, &config).context("training failed")?;
    let seconds = started.elapsed().as_secs_f64();
    let name = args.name.or(file.name).unwrap_or_else(|| {
        out.file_name()
            .map_or("policy".into(), |n| n.to_string_lossy().into_owned())
    });
    let manifest = write_policy(&trained, &demos, &name, &out)
        .with_context(|| format!("cannot write the policy to {}", out.display()))?;
    let tail = &trained.losses[trained.losses.len().saturating_sub(100)..];
    let final_loss = tail.iter().sum::<f32>() / tail.len().max(1) as f32;
    println!(
        "trained {} on {} episodes: {} steps in {seconds:.0} s, final loss {final_loss:.4}, horizon {}, {} action dims{}",
        manifest.name,
        demos.episodes.len(),
        config.steps,
        manifest.actions.horizon,
        manifest.actions.dim,
        if manifest.language.is_some() {
            ", conditioned on words"
        } else {
            ""
        }
    );
    println!(
        "wrote {} (policy.toml, velocity.onnx{}, loss.svg, train.json)",
        out.display(),
        if manifest.language.is_some() {
            ", encoder.onnx, vocab.txt"
        } else {
            ""
        }
    );
    Ok(ExitCode::SUCCESS)
}

/// `demos.json` when there is one, else every arena episode (`*.jsonl`) in file-name order.
fn load_demos(dir: &Path) -> Result<Demos> {
    if dir.join(DEMOS_FILE).is_file() {
        return Ok(Demos::load(dir)?);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "jsonl"))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("no {DEMOS_FILE} and no arena episodes (*.jsonl)");
    }
    let mut dims = None;
    let mut episodes = Vec::with_capacity(files.len());
    for file in &files {
        let reader = DemoReader::open(file)?;
        let header = reader.header();
        let here = (header.obs_dim, header.action_dim);
        if *dims.get_or_insert(here) != here {
            bail!(
                "{}: observation/action sizes {here:?} differ from the other episodes'",
                file.display()
            );
        }
        let instruction = header.instruction.clone();
        let stages = header.stages.clone();
        let steps = reader.collect::<Result<Vec<_>, _>>()?;
        episodes.push(Episode {
            observations: steps
                .iter()
                .map(|s| s.obs.iter().map(|v| f64::from(*v)).collect())
                .collect(),
            // The stage then active names the sub-instruction (none once every stage is done).
            sub_instructions: steps
                .iter()
                .map(|s| stages.get(s.stage).cloned().unwrap_or_default())
                .collect(),
            actions: steps.into_iter().map(|s| s.action).collect(),
            instruction: Some(instruction),
        });
    }
    let (observation_dim, action_dim) = dims.unwrap_or_default();
    // The arena's actions are SO-101 joint positions (five joints, then the jaw).
    Ok(Demos {
        format: DEMOS_FORMAT.into(),
        action_space: ActionSpace::JointPositions,
        action_dim,
        observation_dim,
        delta_scale_m: None,
        gripper: None,
        episodes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_config_file_reads_and_unknown_keys_are_named() {
        let text = r#"
name = "p"
demos = ["a", "b"]
[train]
steps = 7
[language]
vocabulary = "arena"
max_tokens = 24
embedding_dim = 32
"#;
        let file: ConfigFile = toml::from_str(text).expect("parses");
        assert_eq!(file.demos.len(), 2);
        assert_eq!(file.train.steps, Some(7));
        let language = file.language.expect("language").config().expect("arena");
        assert_eq!(language.stage_label_share, 0.5);
        assert_eq!(language.stage_label_lag, 0, "no lag unless asked");
        let lagged: ConfigFile = toml::from_str(&text.replace(
            "embedding_dim = 32",
            "embedding_dim = 32\nstage_label_lag = 20",
        ))
        .expect("parses");
        assert_eq!(
            lagged
                .language
                .expect("language")
                .config()
                .expect("arena")
                .stage_label_lag,
            20
        );
        assert_eq!(&language.vocabulary[..2], ["<pad>", "<unk>"]);
        assert!(language.vocabulary.iter().any(|t| t == "microwave"));
        let err = toml::from_str::<ConfigFile>("[train]\nstep = 7\n").expect_err("typo");
        assert!(err.to_string().contains("step"), "{err}");
    }

    #[test]
    fn every_arena_instruction_fits_the_committed_token_budget() {
        let policy = hymes_policy::Manifest::load(&hymes_policy::arena_policy_dir())
            .expect("the committed arena policy");
        let max = policy.language.expect("conditioned on words").max_tokens;
        for text in hymes_arena::vocabulary_texts() {
            let n = hymes_policy::language::words(&text).len();
            assert!(n <= max, "{text:?} has {n} words, the policy reads {max}");
        }
    }
}
