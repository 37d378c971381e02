//! `hymes check <program.wasm>`: load a program in the sandbox, smoke-call each function once and
//! print a short summary; for anything wrong, exit 1 with one line saying what.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Result;
use hymes_runtime::{CallStats, Grant, Limits, Program, ProgramError, ProgramInfo, grant, smoke};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The program component.
    program: PathBuf,
    /// Instruction for the smoke call of `init`.
    #[arg(long, default_value = smoke::INSTRUCTION)]
    instruction: String,
    /// Fuel budget per call.
    #[arg(long, default_value_t = Limits::default().fuel)]
    fuel: u64,
    /// Wall-clock deadline per call, milliseconds.
    #[arg(long, default_value_t = Limits::default().deadline.as_millis() as u64)]
    deadline_ms: u64,
    /// Linear-memory cap, MiB.
    #[arg(long, default_value_t = (Limits::default().memory_bytes >> 20) as u64)]
    memory_mib: u64,
    /// Directory of trusted public keys: refuse an unsigned, tampered or untrusted artifact
    /// before loading it.
    #[arg(long)]
    trust: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<ExitCode> {
    let bytes = crate::compile_child::read_component(&args.program)?;
    let limits = Limits {
        fuel: args.fuel,
        deadline: Duration::from_millis(args.deadline_ms),
        memory_bytes: usize::try_from(args.memory_mib.saturating_mul(1 << 20))
            .unwrap_or(usize::MAX),
        ..Limits::default()
    };
    let name = args.program.display();
    if let Some(dir) = &args.trust {
        match crate::artifact_cmd::admit(&bytes, dir)? {
            Ok(v) => println!(
                "trusted    {} signed by {}",
                v.digest,
                v.signed_by.join(", ")
            ),
            Err(e) => {
                println!("{name}: {e}");
                return Ok(ExitCode::from(1));
            }
        }
    }
    // Compiled in a bounded child first (time and memory), then here: the same bytes.
    let program = match crate::compile_child::load_bounded(&bytes, limits)? {
        Ok(program) => program,
        Err(line) => {
            println!("{name}: {line}");
            return Ok(ExitCode::from(1));
        }
    };
    match check(program, &args.instruction) {
        Ok(report) => {
            print!("{report}");
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            println!("{name}: {e}");
            Ok(ExitCode::from(1))
        }
    }
}

/// Smoke-call a loaded program; the summary on success.
pub fn check(mut program: Program, instruction: &str) -> Result<String, ProgramError> {
    let info = program.info().clone();
    let mut out = String::new();
    out.push_str(&format!("interface  hymes:program@{}\n", info.interface));
    out.push_str(&format!("exports    {}\n", info.exports.join(", ")));
    out.push_str(&format!("imports    {}\n", imports_summary(&info)));
    out.push_str(&format!(
        "reward     {}\n",
        if info.has_reward { "exported" } else { "none" }
    ));

    let obs = smoke::observation(0);
    let stages = match program.init(instruction, &obs) {
        Ok(m) => m.plan.len(),
        Err(ProgramError::Refused { message, .. }) => {
            out.push_str(&format!(
                "smoke      init declined {instruction:?}: {message} (pass --instruction to smoke-test yours)\n"
            ));
            return Ok(out);
        }
        Err(e) => return Err(e),
    };
    let init = program.last_call().clone();
    program.select(&obs, instruction)?;
    let select = program.last_call().clone();
    program.verify(&smoke::evidence(1))?;
    let verify = program.last_call().clone();
    program.update(true, &smoke::observation(1))?;
    let update = program.last_call().clone();
    out.push_str(&format!("plan       {stages} stages\n"));
    for stats in [&init, &select, &verify, &update] {
        out.push_str(&smoke_line(stats));
    }
    Ok(out)
}

/// Granted imports by name; std's plumbing (trap stubs) and virtualised randomness as counts.
fn imports_summary(info: &ProgramInfo) -> String {
    let mut hymes = Vec::new();
    let (mut stubs, mut random) = (0, 0);
    for import in &info.imports {
        match grant(import, info.interface) {
            Some(Grant::Hymes) => hymes.push(import.as_str()),
            Some(Grant::TrapStub) => stubs += 1,
            Some(Grant::Deterministic) => random += 1,
            None => {}
        }
    }
    let mut parts = vec![if hymes.is_empty() {
        "none of hymes".to_string()
    } else {
        hymes.join(", ")
    }];
    if stubs > 0 {
        parts.push(format!("{stubs} wasi std plumbing (trap stubs)"));
    }
    if random > 0 {
        parts.push(format!("{random} wasi:random (deterministic)"));
    }
    parts.join("; ")
}

fn smoke_line(stats: &CallStats) -> String {
    format!(
        "smoke      {:<7} fuel {:>9}  memory {:>6} KiB\n",
        stats.function,
        stats.fuel_used,
        stats.memory_bytes.div_ceil(1024)
    )
}
