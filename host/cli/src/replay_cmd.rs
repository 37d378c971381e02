//! `hymes replay <trace.mcap> [--program <p.wasm>] [--json]`: re-run a program's verify and
//! update on the evidence a trace recorded, and say per episode whether it makes the recorded
//! stage transitions.
//!
//! Without `--program` the program that recorded the trace is looked for by the name its run
//! header gives (next to the trace, as given, then among the bundled programs embedded in `hymes`)
//! and accepted only when its sha256 matches.
//! With `--program` another file may be given: when its digest differs, a warning says so and the
//! replay starts from that program's own `init`. The replay judges stage events as the run did
//! (its header's PACE settings, or the oracle against each step's recorded truth). Exit 0: every episode replays the same
//! transitions; 1: some episode differs; 2: the replay cannot run.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use hymes_loop::record::Identity;
use hymes_loop::{ReplayReport, StageJudge, Start, Trace, TraceError, TraceReader, replay_from};
use hymes_policy::policy::sha256_hex;
use hymes_runtime::Limits;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The trace: an MCAP file written by `hymes run --trace`.
    trace: PathBuf,
    /// The program to replay; default: the one that recorded the trace, found by its name.
    #[arg(long)]
    program: Option<PathBuf>,
    /// Read a trace a crash cut short up to the cut (its last episode has no outcome).
    #[arg(long)]
    recover: bool,
    /// Print the reports as JSON.
    #[arg(long)]
    json: bool,
}

/// The program a replay runs.
#[derive(Debug, serde::Serialize)]
struct Chosen {
    path: PathBuf,
    sha256: String,
    /// Whether it is the program that recorded the trace (same digest).
    recorded: bool,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let trace = read(&args.trace, args.recover)?;
    let recorded = trace.run.program.as_ref();
    let (path, bytes) = match &args.program {
        Some(path) => {
            let bytes = crate::compile_child::read_component(path)
                .with_context(|| format!("cannot read the program {}", path.display()))?;
            (path.clone(), bytes)
        }
        None => locate(&args.trace, recorded)?,
    };
    let sha256 = sha256_hex(&bytes);
    let same = recorded.is_some_and(|id| same_digest(&id.digest, &sha256));
    if !same {
        let by = match recorded {
            Some(id) => format!("{} (sha256 {})", id.name, id.digest),
            None => "no program (a baseline run)".into(),
        };
        eprintln!(
            "warning: {} (sha256 {sha256}) is not the program that recorded the trace, {by}: \
             each episode replays from its own init",
            path.display()
        );
    }
    let program = crate::compile_child::load_bounded(&bytes, Limits::default())?
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let start = if same { Start::Recorded } else { Start::Init };
    let reports: Vec<ReplayReport> = trace
        .episodes
        .iter()
        // Each episode on its own instance, as the loop runs them (its own episode budgets).
        .map(|episode| replay_from(&mut program.instance(), &trace.run, episode, start))
        .collect();
    let matching = reports.iter().filter(|r| r.matches()).count();
    let chosen = Chosen {
        path,
        sha256,
        recorded: same,
    };
    if args.json {
        let out = serde_json::json!({
            "trace": args.trace,
            "judge": trace.run.judge,
            "program": chosen,
            "episodes": reports,
            "matching": matching,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        if trace.run.judge == StageJudge::Oracle {
            println!(
                "stage events judged by the oracle, as the run was: against its recorded truth"
            );
        }
        print!("{}", text(&reports));
    }
    Ok(if matching == reports.len() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn read(path: &Path, recover: bool) -> Result<Trace> {
    if !recover {
        return TraceReader::open(path).map_err(|e| match e {
            TraceError::Truncated { .. } => {
                anyhow::anyhow!("{e}\nhint: `--recover` replays the episodes before the cut")
            }
            other => other.into(),
        });
    }
    let recovered = TraceReader::recover(path)?;
    if let Some(damage) = &recovered.damage {
        eprintln!("warning: {damage}; replaying what comes before it");
    }
    Ok(recovered.trace)
}

/// The recording program by the name in the run header: next to the trace, as given, then among
/// the bundled programs; the first file whose sha256 matches.
fn locate(trace: &Path, recorded: Option<&Identity>) -> Result<(PathBuf, Vec<u8>)> {
    let Some(id) = recorded else {
        bail!(
            "{} records a baseline run (no program): pass --program <p.wasm> to replay one on its evidence",
            trace.display()
        );
    };
    let name = Path::new(&id.name);
    let dir = trace.parent().unwrap_or(Path::new(""));
    let mut candidates = vec![dir.join(name)];
    if let Some(file) = name.file_name() {
        candidates.push(dir.join(file));
    }
    candidates.push(name.to_path_buf());
    for candidate in candidates {
        if let Ok(bytes) = crate::compile_child::read_component(&candidate)
            && same_digest(&id.digest, &sha256_hex(&bytes))
        {
            return Ok((candidate, bytes));
        }
    }
    // A bundled program (embedded in this binary) by its digest.
    if let Some(bundled) = hymes_eval::bundled()
        .ok()
        .and_then(|b| b.by_sha256(&id.digest))
    {
        return Ok((PathBuf::from(&bundled.file), bundled.bytes.clone()));
    }
    bail!(
        "{} was recorded by {} (sha256 {}), and no file by that name next to it or among the \
         bundled programs has that digest: pass --program <p.wasm>",
        trace.display(),
        id.name,
        id.digest
    )
}

fn same_digest(a: &str, b: &str) -> bool {
    let bare = |d: &str| d.trim().trim_start_matches("sha256:").to_ascii_lowercase();
    bare(a) == bare(b)
}

/// One line per episode, then the count.
fn text(reports: &[ReplayReport]) -> String {
    let mut out = String::new();
    for r in reports {
        let from = match r.start {
            Start::Recorded => "",
            Start::Init => " (from its own init)",
        };
        out.push_str(&format!("episode {} {}{from}: ", r.episode, r.task));
        if r.matches() {
            out.push_str(&format!(
                "same transitions ({})\n",
                transitions(&r.recorded)
            ));
            continue;
        }
        match (&r.divergence, &r.error) {
            (Some(d), _) => out.push_str(&format!(
                "differs at control step {}: recorded {}, replayed {}\n",
                d.control_step,
                stage(d.recorded.as_ref()),
                stage(d.replayed.as_ref())
            )),
            (None, Some(_)) => out.push_str("stopped early\n"),
            (None, None) => out.push_str("transitions at the same steps, from other stages\n"),
        }
        out.push_str(&format!("  recorded: {}\n", transitions(&r.recorded)));
        out.push_str(&format!("  replayed: {}\n", transitions(&r.replayed)));
        if let Some(e) = &r.error {
            out.push_str(&format!("  error: {e}\n"));
        }
    }
    let matching = reports.iter().filter(|r| r.matches()).count();
    out.push_str(&format!(
        "{matching} of {} episodes replay the same transitions\n",
        reports.len()
    ));
    out
}

fn transitions(ts: &[hymes_loop::Transition]) -> String {
    if ts.is_empty() {
        return "no transitions".into();
    }
    ts.iter()
        .map(|t| format!("left {:?} at step {}", t.stage_left, t.control_step))
        .collect::<Vec<_>>()
        .join(", ")
}

fn stage(s: Option<&hymes_loop::ActiveStage>) -> String {
    match s {
        None => "no memory".into(),
        Some(a) => match &a.name {
            Some(name) => format!("stage {} {name:?}", a.index),
            None => format!("stage {} (plan done)", a.index),
        },
    }
}
