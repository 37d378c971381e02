//! The arena's commands: `hymes tasks`, `hymes expert`, `hymes demos` (thin over hymes-arena).

use std::{io::Write, path::PathBuf, process::ExitCode};

use anyhow::{Context, Result, bail};
use hymes_arena::{
    Task,
    demo::{DEMO_SEED_BASE, demo_file_name, record_configuration, record_demo},
    registry, score_expert,
};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

/// The expert must reach this TSR on every task.
const EXPERT_TSR_FLOOR: f64 = 0.95;

#[derive(Debug, clap::Args)]
pub struct TasksArgs {
    /// Print a JSON array of {"id", "category", "episodes", "instruction"}.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
pub struct ExpertArgs {
    /// A task id, or `all`.
    #[arg(long, default_value = "all")]
    task: String,
    /// Write {"rows": [{"task", "category", "episodes", "csr", "tsr"}]} here.
    #[arg(long)]
    report: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct DemosArgs {
    /// Directory for the demo files (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// A task id, or `all`.
    #[arg(long, default_value = "all")]
    task: String,
    /// Episodes per task.
    #[arg(long, default_value_t = 10)]
    episodes: u32,
    /// For transfer tasks: move these objects instead (comma-separated names, e.g. `butter` for
    /// the single-object variant the arena policy is trained on).
    #[arg(long, value_delimiter = ',')]
    objects: Vec<String>,
    /// Record the task's own configuration (e.g. two pours) instead of its demo variant (one
    /// pour, at most two presses).
    #[arg(long)]
    as_is: bool,
    /// Seed of the first episode (then one up per episode); never below the demonstrations'
    /// base, so that no demonstration shares a seed with the evaluation or development seeds.
    #[arg(long, default_value_t = DEMO_SEED_BASE)]
    first_seed: u64,
    /// The arena's physical constants: varied (drawn per episode from its seed: button travel,
    /// the tilt that counts a pour, door travel, object sizes, +-30 %) or nominal.
    #[arg(long, default_value_t = hymes_env::PhysicsVariation::Varied)]
    physics: hymes_env::PhysicsVariation,
}

/// The catalogue items called `names`.
fn items(names: &[String]) -> Result<Vec<hymes_arena::Item>> {
    names
        .iter()
        .map(|name| {
            hymes_arena::Item::ALL
                .into_iter()
                .find(|i| i.name() == name.trim())
                .with_context(|| {
                    let known: Vec<&str> =
                        hymes_arena::Item::ALL.iter().map(|i| i.name()).collect();
                    format!("no object called {name:?} (known: {})", known.join(", "))
                })
        })
        .collect()
}

#[derive(Debug, Serialize)]
struct TaskRow<'a> {
    id: &'a str,
    category: &'a str,
    episodes: u32,
    instruction: &'a str,
}

#[derive(Debug, Serialize)]
struct ScoreRow {
    task: String,
    category: &'static str,
    episodes: u32,
    csr: f64,
    tsr: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    rows: Vec<ScoreRow>,
}

fn select(task: &str) -> Result<Vec<Task>> {
    if task == "all" {
        return Ok(registry());
    }
    match Task::by_id(task) {
        Some(t) => Ok(vec![t]),
        None => {
            let ids: Vec<String> = registry().into_iter().map(|t| t.id).collect();
            bail!(
                "unknown task {task:?}; the tasks are: all, {}",
                ids.join(", ")
            )
        }
    }
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    let style = ProgressStyle::with_template("{msg:>12} [{bar:30}] {pos}/{len} {elapsed}")
        .map(|s| s.progress_chars("=> "))
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_message(what.to_string());
    bar
}

pub fn tasks(args: TasksArgs) -> Result<ExitCode> {
    let tasks = registry();
    let mut out = std::io::stdout().lock();
    if args.json {
        let rows: Vec<TaskRow<'_>> = tasks
            .iter()
            .map(|t| TaskRow {
                id: &t.id,
                category: t.category.as_str(),
                episodes: t.episodes,
                instruction: &t.instruction,
            })
            .collect();
        writeln!(out, "{}", serde_json::to_string_pretty(&rows)?)?;
    } else {
        for t in &tasks {
            writeln!(
                out,
                "{:<40} {:<13} {:>3}  {}",
                t.id,
                t.category.as_str(),
                t.episodes,
                t.instruction
            )?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

pub fn expert(args: ExpertArgs) -> Result<ExitCode> {
    let tasks = select(&args.task)?;
    let total: u64 = tasks.iter().map(|t| u64::from(t.episodes)).sum();
    let progress = bar(total, "episodes");
    let mut rows = Vec::new();
    for task in &tasks {
        let score = score_expert(task, || progress.inc(1));
        rows.push(ScoreRow {
            task: task.id.clone(),
            category: task.category.as_str(),
            episodes: score.episodes,
            csr: score.csr,
            tsr: score.tsr,
        });
    }
    progress.finish_and_clear();
    let mut out = std::io::stdout().lock();
    for r in &rows {
        writeln!(
            out,
            "{:<40} {:<13} {:>3}  csr {:.3}  tsr {:.3}",
            r.task, r.category, r.episodes, r.csr, r.tsr
        )?;
    }
    let below: Vec<String> = rows
        .iter()
        .filter(|r| r.tsr < EXPERT_TSR_FLOOR)
        .map(|r| r.task.clone())
        .collect();
    if let Some(path) = &args.report {
        let text = serde_json::to_string_pretty(&Report { rows })?;
        std::fs::write(path, text + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if below.is_empty() {
        Ok(ExitCode::SUCCESS)
    } else {
        writeln!(
            out,
            "expert TSR below {EXPERT_TSR_FLOOR} on: {}",
            below.join(", ")
        )?;
        Ok(ExitCode::from(1))
    }
}

pub fn demos(args: DemosArgs) -> Result<ExitCode> {
    if args.first_seed < DEMO_SEED_BASE {
        bail!(
            "--first-seed {} is below {DEMO_SEED_BASE}: demonstration seeds must not overlap the evaluation or development seeds",
            args.first_seed
        );
    }
    let mut tasks = select(&args.task)?;
    if !args.objects.is_empty() {
        let objects = items(&args.objects)?;
        if let Some(t) = tasks
            .iter()
            .find(|t| !matches!(t.kind, hymes_arena::TaskKind::Transfer { .. }))
        {
            bail!("--objects applies to transfer tasks; {} is not one", t.id);
        }
        tasks = tasks.iter().map(|t| t.with_objects(&objects)).collect();
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let progress = bar(tasks.len() as u64 * u64::from(args.episodes), "demos");
    let (mut kept, mut dropped) = (0u32, 0u32);
    for task in &tasks {
        for k in 0..u64::from(args.episodes) {
            let seed = args.first_seed.saturating_add(k);
            let path = args.out.join(demo_file_name(task, seed));
            let summary = if args.as_is {
                record_configuration(task, seed, args.physics, &path)?
            } else {
                record_demo(task, seed, args.physics, &path)?
            };
            if summary.tsr < 1.0 {
                // keep only successful demonstrations
                std::fs::remove_file(&path)
                    .with_context(|| format!("cannot remove {}", path.display()))?;
                dropped += 1;
            } else {
                kept += 1;
            }
            progress.inc(1);
        }
    }
    progress.finish_and_clear();
    println!(
        "{kept} demonstrations in {} ({dropped} failed episodes dropped)",
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
