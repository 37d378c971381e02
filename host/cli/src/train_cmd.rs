//! `hymes train --demos <dir> --out <policy dir>`: fit the flow-matching velocity field on
//! demonstrations, export it to ONNX and write a policy folder with its manifest, loss curve and
//! the settings that reproduce it (host/policy/POLICY_FORMAT.md).
//!
//! `<dir>` holds either `demos.json` (the generic `hymes-demos/1` format) or the arena's
//! JSON-lines episodes (`*.jsonl`, as `hymes demos` writes them), read in file-name order.
//! `--demos` may repeat: the folders' episodes are used in the order given.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use hymes_arena::demo::DemoReader;
use hymes_policy::policy::ActionSpace;
use hymes_policy::train::demos::Episode;
use hymes_policy::train::{DEMOS_FILE, DEMOS_FORMAT, Demos, TrainConfig, train, write_policy};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder holding demos.json or arena episodes (*.jsonl); repeat to add folders, in order.
    #[arg(long, required = true)]
    demos: Vec<PathBuf>,
    /// Policy folder to write (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// The policy's name in its manifest (default: the output folder's name).
    #[arg(long)]
    name: Option<String>,
    /// Seed of every random draw: the same seed and data give the same weights.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Optimiser steps.
    #[arg(long, default_value_t = 3000)]
    steps: usize,
    /// Examples per step.
    #[arg(long, default_value_t = 128)]
    batch: usize,
    /// Chunk steps the policy predicts.
    #[arg(long, default_value_t = 8)]
    horizon: usize,
    /// Width of the hidden layers.
    #[arg(long, default_value_t = 128)]
    hidden: usize,
    /// Number of hidden layers.
    #[arg(long, default_value_t = 3)]
    layers: usize,
    /// AdamW learning rate.
    #[arg(long, default_value_t = 2e-3)]
    learning_rate: f64,
    /// Euler steps at inference, written to the manifest.
    #[arg(long, default_value_t = 10)]
    sampling_steps: usize,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let mut demos: Option<Demos> = None;
    for dir in &args.demos {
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
        bail!("no --demos folder given")
    };
    let config = TrainConfig {
        seed: args.seed,
        steps: args.steps,
        batch: args.batch,
        learning_rate: args.learning_rate,
        horizon: args.horizon,
        hidden: args.hidden,
        layers: args.layers,
        sampling_steps: args.sampling_steps,
        progress: !args.quiet,
        ..TrainConfig::default()
    };
    let trained = train(&demos, &config).context("training failed")?;
    let name = args.name.unwrap_or_else(|| {
        args.out
            .file_name()
            .map_or("policy".into(), |n| n.to_string_lossy().into_owned())
    });
    let manifest = write_policy(&trained, &demos, &name, &args.out)
        .with_context(|| format!("cannot write the policy to {}", args.out.display()))?;
    let tail = &trained.losses[trained.losses.len().saturating_sub(100)..];
    let final_loss = tail.iter().sum::<f32>() / tail.len().max(1) as f32;
    println!(
        "trained {} on {} episodes: {} steps, final loss {final_loss:.4}, horizon {}, {} action dims",
        manifest.name,
        demos.episodes.len(),
        config.steps,
        manifest.actions.horizon,
        manifest.actions.dim
    );
    println!(
        "wrote {} (policy.toml, velocity.onnx, loss.svg, train.json)",
        args.out.display()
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
        let steps = reader.collect::<Result<Vec<_>, _>>()?;
        episodes.push(Episode {
            observations: steps
                .iter()
                .map(|s| s.obs.iter().map(|v| f64::from(*v)).collect())
                .collect(),
            actions: steps.into_iter().map(|s| s.action).collect(),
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
