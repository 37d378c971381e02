//! `hymes validate` and `hymes merge`: the yes-or-no a CI job asks of a candidate program before any
//! robot runs it, with a reason for every check. The checks, the shards and the merge are
//! hymes-eval's ([`hymes_eval::validate`], [`hymes_eval::merge_labelled`]); this file parses the
//! arguments, reads the files, prints the checks and writes the report and the JUnit file.
//!
//! Checks, each a JUnit test case: `load`, `trust` (with `--trust`), `limits`, `determinism`,
//! `scores` (`--min-tsr` / `--min-csr`) and `reference` (`--reference`, `--max-regression`).
//! Exit codes: 0 every check passed (or was skipped), 1 a check failed, 2 the command could not
//! run. Shards: `--shard I/N` is 1-based (`1/N` .. `N/N`, as a Slurm array's `1-N`); `merge`
//! recomputes the checks from the shards' episodes: its report equals the one-machine report in
//! everything but `execution`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use hymes_eval::{Candidate, Report, Shard, Status, ValidateSpec};
use hymes_loop::{Actor, PhysicsVariation, VlmBackend};

#[derive(Debug, clap::Args)]
pub struct ValidateArgs {
    /// The candidate program (a component or a packed artifact).
    program: PathBuf,
    /// Tasks to run it on: comma-separated ids, or `all` for every registry task (default: the
    /// tasks or families its artifact manifest names; a bare component needs this).
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<String>,
    /// Episodes per task (default: the task's protocol count).
    #[arg(long)]
    episodes: Option<u32>,
    /// First seed; episode k of a task uses seed S + k.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Refuse the program (check `trust` fails) unless it is an intact artifact signed by a key in
    /// this folder; the reference program must pass it too.
    #[arg(long)]
    trust: Option<PathBuf>,
    /// Lowest acceptable task success rate, 0..1.
    #[arg(long, default_value_t = 0.0)]
    min_tsr: f64,
    /// Lowest acceptable completed-stage rate, 0..1.
    #[arg(long, default_value_t = 0.0)]
    min_csr: f64,
    /// A program to compare against on the same jobs.
    #[arg(long)]
    reference: Option<PathBuf>,
    /// Largest acceptable TSR drop below the reference's, 0..1.
    #[arg(long, requires = "reference", default_value_t = 0.0)]
    max_regression: f64,
    /// Smallest TSR gain over the reference's the candidate must show, 0..1 (what `hymes learn`
    /// asks of a candidate: its --margin).
    #[arg(long, requires = "reference", default_value_t = 0.0)]
    min_gain: f64,
    /// Record the candidate's episodes (this shard's) as an MCAP trace here, for `hymes replay`.
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Run only shard I of N (1-based: 1/N .. N/N); `hymes merge` combines the shards' reports.
    #[arg(long)]
    shard: Option<Shard>,
    /// The motor policy: a policy folder (ONNX graphs, or a `[remote]` manifest naming a
    /// velocity server) or a server's address, ws://HOST:PORT (default: the committed arena
    /// policy).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Let the arena's scripted expert move the arm (tests the program, not the policy).
    #[arg(long)]
    expert: bool,
    /// Worker threads (default: one per core).
    #[arg(long, default_value_t = 0)]
    workers: usize,
    /// Where VLM verdicts come from: simulated, none, or openai:<url> (an OpenAI-compatible
    /// server; model from HYMES_VLM_MODEL, bearer key from HYMES_VLM_API_KEY). A real VLM is not
    /// deterministic: the `determinism` check then compares answers that may differ.
    #[arg(long, default_value = "simulated")]
    vlm: VlmBackend,
    /// The arena's physical constants: varied (drawn per episode from its seed, +-30 %) or
    /// nominal.
    #[arg(long, default_value_t = PhysicsVariation::Varied)]
    physics: PhysicsVariation,
    /// Bound on compiling the candidate, seconds: it compiles in a child process first, killed
    /// past this (a hostile component can make compiling hang or blow up).
    #[arg(long, default_value_t = 30.0, value_parser = parse_seconds)]
    compile_timeout: f64,
    /// Bound on the memory the compiling child may take, MiB (Unix; a typical program compiles
    /// in under 32).
    #[arg(long, default_value_t = 1024, value_parser = parse_mib)]
    compile_memory: u64,
    /// Where to write the JSON report.
    #[arg(long)]
    report: PathBuf,
    /// Also write the checks as JUnit XML.
    #[arg(long)]
    junit: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// The shard reports (`hymes validate --shard I/N --report ...`), one per shard, any order.
    #[arg(required = true)]
    reports: Vec<PathBuf>,
    /// Where to write the merged JSON report.
    #[arg(long)]
    report: PathBuf,
    /// Also write the merged checks as JUnit XML.
    #[arg(long)]
    junit: Option<PathBuf>,
}

/// A positive, finite number of seconds.
fn parse_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 && x < 1e9 => Ok(x),
        _ => Err(format!("{text:?} is not a positive number of seconds")),
    }
}

fn parse_mib(text: &str) -> Result<u64, String> {
    match text.parse::<u64>() {
        Ok(x) if (1..=1 << 30).contains(&x) => Ok(x),
        _ => Err(format!("{text:?} is not a positive whole number of MiB")),
    }
}

fn exit_code(report: &Report) -> ExitCode {
    if report.passed {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

pub fn validate(args: ValidateArgs) -> Result<ExitCode> {
    let bytes = crate::compile_child::read_component(&args.program)?;
    let name = |p: &Path| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let candidate = Candidate::new(name(&args.program), bytes);
    let manifest = candidate.manifest();
    let tasks = hymes_eval::tasks_for(
        &args.tasks,
        manifest.as_ref().map(|m| &m.tasks[..]),
        &args.program.display().to_string(),
    )?;
    let reference = match &args.reference {
        Some(path) => Some(Candidate::new(
            name(path),
            crate::compile_child::read_component(path)
                .with_context(|| format!("cannot use the reference {}", path.display()))?,
        )),
        None => None,
    };
    let mut spec = ValidateSpec::new(candidate, tasks);
    spec.reference = reference;
    spec.episodes = args.episodes;
    spec.seed = args.seed;
    spec.trust = crate::run_cmd::trust_policy(args.trust.as_deref())?;
    spec.min_tsr = args.min_tsr;
    spec.min_csr = args.min_csr;
    spec.max_regression = args.max_regression;
    spec.min_gain = args.min_gain;
    spec.record = args.trace.clone();
    spec.shard = args.shard.unwrap_or_default();
    spec.policy = hymes_eval::policy_for(args.policy.as_deref());
    spec.actor = if args.expert {
        Actor::Expert
    } else {
        Actor::Policy
    };
    spec.workers = args.workers;
    spec.vlm = args.vlm;
    spec.physics = args.physics;
    // Compile in a bounded child (the bytes checked above, not the file again): a candidate that
    // hangs or blows up the compiler costs the bound, not this process.
    spec.compiler = Arc::new(crate::compile_child::ChildCompiler {
        bound: Some(Duration::from_secs_f64(args.compile_timeout)),
        memory_mib: args.compile_memory,
    });
    let report = hymes_eval::validate(&spec)?;
    emit(&report, &args.report, args.junit.as_deref())?;
    Ok(exit_code(&report))
}

pub fn merge(args: MergeArgs) -> Result<ExitCode> {
    let mut shards: Vec<(String, Report)> = Vec::new();
    for path in &args.reports {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let report = Report::from_json(&text)
            .with_context(|| format!("{} is not a `hymes validate` report", path.display()))?;
        shards.push((path.display().to_string(), report));
    }
    let report = hymes_eval::merge_labelled(&shards)?;
    emit(&report, &args.report, args.junit.as_deref())?;
    Ok(exit_code(&report))
}

/// Prints the checks, writes the report and the JUnit file.
fn emit(report: &Report, json: &Path, junit: Option<&Path>) -> Result<()> {
    for c in &report.checks {
        println!("{} {:<12} {}", c.status.tag(), c.name, c.reason);
        if c.status == Status::Fail {
            for d in c.details.iter().take(10) {
                println!("     {:<12} {d}", "");
            }
        }
    }
    let e = &report.execution;
    println!(
        "{} {}: shard(s) {} of {}, {} episodes",
        if report.passed { "passed" } else { "FAILED" },
        report.program.name,
        e.shards
            .iter()
            .map(u32::to_string)
            .collect::<Vec<_>>()
            .join(","),
        e.of,
        report.outcomes.len()
    );
    write(json, &report.to_json())?;
    println!("report: {}", json.display());
    if let Some(path) = junit {
        write(path, &hymes_eval::junit_xml(report))?;
        println!("junit: {}", path.display());
    }
    Ok(())
}

fn write(path: &Path, text: &str) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}
