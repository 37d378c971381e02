//! `hymes learn`: a coding agent revises a program crate round by round (hymes-learn); every
//! program is validated by hymes-eval, as `hymes validate` does. This file parses the flags and
//! supplies what only the CLI has: the bounded wasm32-wasip2 build (`build.rs`) and the bounded
//! compile of each candidate in a child process (`compile_child.rs`).
//!
//! ```sh
//! hymes learn --program plugins/drafts/counting --task real-button-count --rounds 5 \
//!     --agent 'claude -p "$(cat PROMPT.md)" --allowedTools Edit,Write,Read' --agent-env ANTHROPIC_API_KEY
//! hymes learn --program plugins/drafts/counting --task real-button-count \
//!     --agent openai:http://127.0.0.1:8000/v1 --agent-model Qwen/Qwen3-Coder   # key: HYMES_LEARN_API_KEY
//! ```
//!
//! Exit codes: 0 it ran (whether or not a candidate was kept: the report says), 2 it could not.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use hymes_arena::Task;
use hymes_eval::TaskScore;
use hymes_learn::{Agent, Builder, ChatConfig, Learner, Settings, Validator};
use hymes_loop::{Actor, VlmBackend};

use crate::compile_child::{COMPILE_MEMORY_MIB, ChildCompiler};
use crate::run_cmd::policy_for;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The program to start from: a program crate (a folder with a Cargo.toml; a workspace
    /// member is made standalone in the agent's copy) or a Python program (a folder with an
    /// app.py or a pyproject.toml, built as `hymes build` does).
    #[arg(long)]
    program: PathBuf,
    /// The tasks it is learned on, by id (repeat the flag or separate with commas).
    #[arg(long = "task", value_delimiter = ',', required = true)]
    tasks: Vec<String>,
    /// The agent: a shell command run in the round's workspace (the prompt in PROMPT.md, on
    /// stdin and in $HYMES_LEARN_PROMPT), or openai:<url> for an OpenAI-compatible chat server
    /// (<url> the API base, e.g. http://127.0.0.1:8000/v1).
    #[arg(long)]
    agent: String,
    /// Rounds to run (a rerun with the same --out goes on after the last finished one).
    #[arg(long, default_value_t = 3)]
    rounds: u32,
    /// The output folder: state.json, round-NNN/, program.wasm (the last kept artifact),
    /// report.json, tsr.svg.
    #[arg(long, default_value = "target/learn")]
    out: PathBuf,
    /// Development episodes per task and round (seeds --seed..).
    #[arg(long, default_value_t = 10)]
    episodes: u32,
    /// First development seed (10000 and up: EVALUATION.md rule 4).
    #[arg(long, default_value_t = 10_000)]
    seed: u64,
    /// Held-out episodes per task on evaluation seeds, for the first and the last kept program
    /// (0: none).
    #[arg(long, default_value_t = 10)]
    eval_episodes: u32,
    /// First evaluation seed.
    #[arg(long, default_value_t = 0)]
    eval_seed: u64,
    /// How much higher a candidate's TSR must be than the current program's to be kept, 0..1.
    #[arg(long, default_value_t = 0.05)]
    margin: f64,
    /// The agent's time bound per round, seconds (its whole process group is killed past it).
    #[arg(long, default_value_t = 900)]
    agent_timeout: u64,
    /// The candidate's build bound, seconds.
    #[arg(long, default_value_t = 600)]
    build_timeout: u64,
    /// A further variable the agent command inherits, by name (its API key, say); repeatable.
    /// Only PATH, HOME, LANG and a few others pass otherwise.
    #[arg(long = "agent-env")]
    agent_env: Vec<String>,
    /// The chat model (openai: agents; default $HYMES_LEARN_MODEL). Its key comes from
    /// $HYMES_LEARN_API_KEY only, never a flag, and is never written anywhere.
    #[arg(long)]
    agent_model: Option<String>,
    /// The motor policy (default: the committed arena policy).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Let the arena's scripted expert move the arm (tests the program, not the policy).
    #[arg(long)]
    expert: bool,
    /// Worker threads (default: one per core).
    #[arg(long, default_value_t = 0)]
    workers: usize,
    /// Where VLM verdicts come from: simulated, none, or openai:<url>.
    #[arg(long, default_value = "simulated")]
    vlm: VlmBackend,
    /// Cargo's target folder for the builds (default: target/ in --out). Runs may share one (the
    /// dependencies are built once): a run holds a lock on it while it builds and copies out a
    /// candidate, so runs at the same time take turns.
    #[arg(long)]
    target_dir: Option<PathBuf>,
    /// Bound on compiling each candidate in a child process, seconds.
    #[arg(long, default_value_t = 30)]
    compile_timeout: u64,
}

/// `hymes build`'s bounded cargo build, seeing only the agent's allow-list of variables: a
/// candidate's build script runs on this machine and must not read this process's secrets (an
/// API key in `HYMES_LEARN_API_KEY`, say). A failed build's error ends with the end of cargo's
/// output (the compiler's errors), which the next round's digest shows the agent.
#[derive(Debug)]
struct CargoBuilder;

impl Builder for CargoBuilder {
    fn build(&self, dir: &Path, target: &Path, timeout: Duration) -> Result<PathBuf, String> {
        if crate::build_python::is_python_program(dir) {
            // A Python program: componentize-py, as `hymes build` runs it, into the target
            // folder (learn holds its lock until the component is copied out).
            let out = target.join("python").join("program.wasm");
            return crate::build_python::build_in_env(
                dir,
                &out,
                timeout,
                Some(hymes_learn::ALLOWED_ENV),
            )
            .map(|()| out)
            .map_err(|e| format!("{e:#}"));
        }
        crate::build::build_component_in_env(dir, Some(target), timeout, hymes_learn::ALLOWED_ENV)
            .map_err(|e| format!("{e:#}"))
    }
}

pub fn run(args: Args) -> Result<ExitCode> {
    let started = Instant::now();
    let mut tasks = Vec::new();
    for id in &args.tasks {
        let task =
            Task::by_id(id).with_context(|| format!("no task {id:?}: `hymes tasks` lists them"))?;
        if !tasks.contains(&task) {
            tasks.push(task);
        }
    }
    hymes_learn::language(&args.program)
        .map_err(|e| anyhow::anyhow!("--program {}: {e}", args.program.display()))?;
    let chat = ChatConfig {
        model: args
            .agent_model
            .clone()
            .or_else(|| std::env::var(hymes_learn::MODEL_VAR).ok())
            .unwrap_or_else(|| ChatConfig::default().model),
        api_key: std::env::var(hymes_learn::API_KEY_VAR)
            .ok()
            .filter(|k| !k.is_empty()),
        ca_file: std::env::var_os(hymes_loop::https::CA_FILE_VAR)
            .filter(|f| !f.is_empty())
            .map(std::path::PathBuf::from),
        ..ChatConfig::default()
    };
    let agent = Agent::parse(&args.agent, chat, args.agent_env.clone())?;
    let policy = policy_for(args.policy.as_deref());
    let actor = if args.expert {
        Actor::Expert
    } else {
        Actor::Policy
    };
    // Fails early, naming the policy, rather than in round 0's validation.
    hymes_eval::policy_identity(&policy)?;
    let validator = Validator {
        tasks,
        policy,
        actor,
        workers: args.workers,
        vlm: args.vlm.clone(),
        compiler: Arc::new(ChildCompiler {
            bound: Some(Duration::from_secs(args.compile_timeout.max(1))),
            memory_mib: COMPILE_MEMORY_MIB,
        }),
    };
    let settings = Settings {
        program: args.program.clone(),
        out: args.out.clone(),
        rounds: args.rounds,
        seed: args.seed,
        episodes: args.episodes,
        eval_seed: args.eval_seed,
        eval_episodes: args.eval_episodes,
        margin: args.margin,
        agent_timeout: Duration::from_secs(args.agent_timeout),
        build_timeout: Duration::from_secs(args.build_timeout),
        actor: if args.expert { "expert" } else { "policy" }.into(),
        // Absolute: cargo runs in each workspace.
        target_dir: args
            .target_dir
            .as_ref()
            .map(|d| std::path::absolute(d).unwrap_or_else(|_| d.clone())),
    };
    let progress = |line: &str| {
        eprintln!("[{:>6.1}s] {line}", started.elapsed().as_secs_f64());
    };
    let learner = Learner {
        settings,
        agent: &agent,
        builder: &CargoBuilder,
        validator: &validator,
        progress: &progress,
    };
    let report = learner.run()?;
    println!(
        "hymes learn: TSR {:.3} -> {:.3} on development seeds {}..={} ({} round(s), {} kept)",
        report.initial.tsr,
        report.last.tsr,
        report.development_seeds[0],
        report.development_seeds[1],
        report.rounds.len(),
        report.rounds.iter().filter(|r| r.kept).count()
    );
    for r in &report.rounds {
        println!(
            "  round {:>3} {:<8} {}",
            r.round,
            if r.kept { "kept" } else { "rejected" },
            r.reason
        );
    }
    if let Some(h) = &report.heldout {
        let all = |s: &[TaskScore]| s.iter().find(|s| s.task == "*").map_or(0.0, |s| s.tsr);
        println!(
            "held-out (evaluation seeds {}..={}): TSR {:.3} -> {:.3}",
            h.seeds[0],
            h.seeds[1],
            all(&h.initial),
            all(&h.last)
        );
    }
    let out = &args.out;
    println!(
        "last kept program: {}",
        out.join(&report.last_artifact).display()
    );
    println!(
        "report: {} and {}",
        out.join("report.json").display(),
        out.join("tsr.svg").display()
    );
    Ok(ExitCode::SUCCESS)
}
