//! Compiling an untrusted component in a child process with a wall-clock and a memory bound.
//!
//! Compiling can hang or blow up on hostile input (not a wasmtime vulnerability class, a cost
//! one). `hymes validate`, which may judge many candidates in a row on a CI machine, first compiles
//! each in a child (`hymes __compile <file>`, hidden), killed when it overruns the time bound and
//! unable to take more memory than the memory bound (on Unix: `RLIMIT_DATA`, which counts the heap
//! and private writable mappings; a typical program compiles in under 32 MiB), so a hostile
//! candidate costs at most the bounds and cannot take the validating process or machine down. The
//! child's result is not reused: the parent compiles again (the same bytes, the same engine, so
//! the same outcome, now known to finish) rather than trust precompiled code from a process that
//! handled untrusted input.

use std::io::Read;
use std::path::Path;
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use hymes_runtime::{Limits, Sandbox};

/// `hymes __compile <file> [--memory-mib N]`: cap this process's memory, compile and link the
/// component; exit 0, or 1 with one line on stderr saying why not.
pub fn child(path: &Path, memory_mib: Option<u64>) -> ExitCode {
    if let Some(mib) = memory_mib
        && let Err(line) = cap_memory(mib)
    {
        eprintln!("{line}");
        return ExitCode::from(1);
    }
    let outcome = std::fs::read(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))
        .and_then(|bytes| {
            Sandbox::new(Limits::default())
                .and_then(|s| s.load(&bytes))
                .map(drop)
                .map_err(|e| e.to_string())
        });
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(line) => {
            eprintln!("{line}");
            ExitCode::from(1)
        }
    }
}

/// Caps this process's data segment and private writable mappings at `mib` MiB.
#[cfg(unix)]
fn cap_memory(mib: u64) -> Result<(), String> {
    let bytes = mib.saturating_mul(1 << 20);
    rlimit::setrlimit(rlimit::Resource::DATA, bytes, bytes)
        .map_err(|e| format!("cannot cap the compiling process's memory at {mib} MiB: {e}"))
}

/// Elsewhere only the time bound holds.
#[cfg(not(unix))]
fn cap_memory(_mib: u64) -> Result<(), String> {
    Ok(())
}

/// What a compiling child says when it ran out of memory: Rust's allocation-failure message
/// (then it aborts), or an operating-system refusal passed on (ENOMEM for a mapping, EAGAIN for
/// a thread's stack: the memory cap is the only limit the child sets).
fn out_of_memory(said: &str) -> bool {
    ["memory allocation of", "(os error 12)", "(os error 11)"]
        .iter()
        .any(|s| said.contains(s))
}

/// Compile `path` in a child process of this executable, giving up (and killing it) after
/// `bound`, its memory capped at `memory_mib` MiB. `Ok(Ok(()))`: it compiles; `Ok(Err(line))`:
/// it does not, and why; `Err`: the child could not be run at all.
pub fn compile_bounded(
    path: &Path,
    bound: Duration,
    memory_mib: u64,
) -> Result<Result<(), String>> {
    let exe =
        std::env::current_exe().context("cannot find this executable to compile in a child")?;
    let mut child = Command::new(exe)
        .arg("__compile")
        .arg(path)
        .arg("--memory-mib")
        .arg(memory_mib.to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .env("HYMES_LOG", "error")
        .spawn()
        .context("cannot start a child process to compile the program")?;
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child
            .try_wait()
            .context("cannot wait for the compiling child")?
        {
            break status;
        }
        if started.elapsed() > bound {
            // It may have finished in between: either way it is gone after this.
            let _ = child.kill();
            let _ = child.wait();
            return Ok(Err(format!(
                "cannot compile the program: compiling took longer than {bound:?} (the child \
                 process compiling it was killed)"
            )));
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let mut said = String::new();
    if let Some(mut err) = child.stderr.take() {
        // One line is all the child writes; cap what is read all the same.
        let _ = err.by_ref().take(64 << 10).read_to_string(&mut said);
    }
    if status.success() {
        return Ok(Ok(()));
    }
    if out_of_memory(&said) {
        return Ok(Err(format!(
            "cannot compile the program: compiling needed more than the {memory_mib} MiB memory \
             bound (the child process compiling it ran out: {})",
            said.lines()
                .find(|l| out_of_memory(l))
                .unwrap_or_default()
                .trim()
                .trim_start_matches("cannot compile the program: ")
        )));
    }
    let line = said
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .map(str::to_string)
        .unwrap_or_else(|| format!("the compiling child process failed ({status})"));
    Ok(Err(line))
}
