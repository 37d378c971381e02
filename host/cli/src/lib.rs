//! `hymes`: build, check and run memory programs that steer robot policies.
//!
//! Thin over the libraries: each subcommand parses its arguments, calls into `hymes-runtime` (and
//! the other host crates), and prints. Exit codes: 0 success, 1 the thing checked is bad, 2 the
//! command could not run (bad arguments, unreadable file).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub mod arena_cmd;
pub mod artifact_cmd;
pub mod build;
pub mod build_python;
pub mod chart;
pub mod check;
pub mod compile_child;
pub mod detector_args;
pub mod learn_cmd;
pub mod registry_cmd;
pub mod replay_cmd;
pub mod robot_cmd;
pub mod run_cmd;
pub mod serve_cmd;
pub mod train_cmd;
pub mod validate_cmd;

/// hymes: a sandboxed runtime for memory programs that steer frozen robot policies.
#[derive(Debug, Parser)]
#[command(name = "hymes", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Allow plain HTTP to an oci:// registry that is not on this machine (loopback registries
    /// always use it).
    #[arg(long, global = true)]
    insecure: bool,
    /// Refuse an oci://...:<tag> program whose digest is not the one this lock file pins
    /// (`hymes pull --lock FILE` records it).
    #[arg(long, global = true, value_name = "LOCK_FILE")]
    locked: Option<std::path::PathBuf>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Compile a program (a Rust crate or a Python program) to a WebAssembly component.
    Build(build::Args),
    /// Load a program in the sandbox, smoke-call it and summarise it.
    Check(check::Args),
    /// List the arena's tasks.
    Tasks(arena_cmd::TasksArgs),
    /// Run the scripted experts and report CSR/TSR per task.
    Expert(arena_cmd::ExpertArgs),
    /// Record the experts' demonstrations.
    Demos(arena_cmd::DemosArgs),
    /// Pack a program component and a manifest into an artifact.
    Pack(artifact_cmd::PackArgs),
    /// Show an artifact's manifest, digest, interface, exports, imports and signatures.
    Inspect(artifact_cmd::InspectArgs),
    /// Make an ed25519 key pair for signing artifacts.
    Keygen(artifact_cmd::KeygenArgs),
    /// Add a signature to an artifact.
    Sign(artifact_cmd::SignArgs),
    /// Exit 0 only if the artifact is intact and signed by a trusted key.
    Verify(artifact_cmd::VerifyArgs),
    /// Push a signed artifact to an OCI registry (oci://<registry>/<repository>[:<tag>]).
    Push(registry_cmd::PushArgs),
    /// Pull an artifact from an OCI registry by tag or digest, checked against its digests.
    Pull(registry_cmd::PullArgs),
    /// Walk an artifact's parents through its registry repository and print the history.
    Lineage(registry_cmd::LineageArgs),
    /// Train a flow-matching policy on demonstrations and export it as a policy folder.
    Train(train_cmd::Args),
    /// Run one task's episodes: the policy steered by a program (HyMeS) or unsteered.
    Run(run_cmd::RunArgs),
    /// The whole arena, baseline vs HyMeS with the same weights: the paper's Table 1.
    Bench(run_cmd::BenchArgs),
    /// Serve steered action chunks over openpi's websocket policy protocol (LIBERO, RoboMemArena).
    Serve(serve_cmd::Args),
    /// Re-run a program's verify and update on a trace's recorded evidence.
    Replay(replay_cmd::Args),
    /// A real SO-101 on a serial port: scan, calibrate, status, home, run (docs/so101.md).
    Robot(robot_cmd::RobotArgs),
    /// Validate a candidate program for CI: load, trust, limits, determinism, scores, reference.
    Validate(validate_cmd::ValidateArgs),
    /// Combine `validate --shard` reports into the report one machine would have written.
    Merge(validate_cmd::MergeArgs),
    /// Let a coding agent revise a program round by round, keeping only validated improvements.
    Learn(learn_cmd::Args),
    /// Compile a component and exit (how every load bounds compiling in a child process).
    #[command(name = "__compile", hide = true)]
    Compile {
        file: std::path::PathBuf,
        /// Cap on the process's data (heap and private writable mappings), MiB.
        #[arg(long)]
        memory_mib: Option<u64>,
        /// Write the compiled code into this compiled-code cache directory.
        #[arg(long)]
        cache_dir: Option<std::path::PathBuf>,
    },
}

/// Run the command line; the binary's `main`.
pub fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("HYMES_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    registry_cmd::configure(registry_cmd::PullConfig {
        insecure: cli.insecure,
        locked: cli.locked.clone(),
    });
    let result = match cli.command {
        Command::Build(args) => build::run(args),
        Command::Check(args) => check::run(args),
        Command::Tasks(args) => arena_cmd::tasks(args),
        Command::Expert(args) => arena_cmd::expert(args),
        Command::Demos(args) => arena_cmd::demos(args),
        Command::Pack(args) => artifact_cmd::pack(args),
        Command::Inspect(args) => artifact_cmd::inspect(args),
        Command::Keygen(args) => artifact_cmd::keygen(args),
        Command::Sign(args) => artifact_cmd::sign(args),
        Command::Verify(args) => artifact_cmd::verify(args),
        Command::Push(args) => registry_cmd::push(args),
        Command::Pull(args) => registry_cmd::pull(args),
        Command::Lineage(args) => registry_cmd::lineage(args),
        Command::Train(args) => train_cmd::run(args),
        Command::Run(args) => run_cmd::run(args),
        Command::Bench(args) => run_cmd::bench(args),
        Command::Serve(args) => serve_cmd::run(args),
        Command::Replay(args) => replay_cmd::run(args),
        Command::Robot(args) => robot_cmd::run(args),
        Command::Validate(args) => validate_cmd::validate(args),
        Command::Merge(args) => validate_cmd::merge(args),
        Command::Learn(args) => learn_cmd::run(args),
        Command::Compile {
            file,
            memory_mib,
            cache_dir,
        } => return compile_child::child(&file, memory_mib, cache_dir.as_deref()),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
