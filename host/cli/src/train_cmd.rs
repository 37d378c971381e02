//! `hymes train --demos <dir> --out <policy dir>`: fit the flow-matching velocity field on
//! demonstrations (`<dir>/demos.json`, host/policy/POLICY_FORMAT.md), export it to ONNX and write
//! a policy folder with its manifest, loss curve and the settings that reproduce it.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use hymes_policy::train::{Demos, TrainConfig, train, write_policy};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder holding demos.json.
    #[arg(long)]
    demos: PathBuf,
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
    let demos = Demos::load(&args.demos)
        .with_context(|| format!("cannot use the demonstrations in {}", args.demos.display()))?;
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
        args.out.file_name().map_or("policy".into(), |n| n.to_string_lossy().into_owned())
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
    println!("wrote {} (policy.toml, velocity.onnx, loss.svg, train.json)", args.out.display());
    Ok(ExitCode::SUCCESS)
}
