//! Compiling an untrusted component in a child process with a wall-clock and a memory bound.
//!
//! Compiling can hang or blow up on hostile input (not a wasmtime vulnerability class, a cost
//! one). Every command that loads a program (`check`, `run`, `bench`, `validate` and its
//! `--reference`, `replay`, `inspect`) does it through [`load_bounded`]: the file's size checked
//! before it is read ([`read_component`]), then the bytes compiled first in a child (`hymes
//! __compile -`, hidden, given exactly those bytes on its stdin), killed when it overruns the time bound and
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

use anyhow::{Context, Result, bail};
use hymes_runtime::{Limits, Program, Sandbox};

/// Default bound on the memory a compiling child may take, MiB (Unix; a typical program compiles
/// in under 32).
pub const COMPILE_MEMORY_MIB: u64 = 1024;

/// Load an untrusted component from its bytes: compiled in a bounded child process first (the
/// default bounds: [`Limits::compile_timeout`], [`COMPILE_MEMORY_MIB`]), then here, the same
/// bytes, so a component that hangs or blows up the compiler costs the bounds, not this process.
/// `Ok(Err(line))`: it does not load, and why (one line); `Err`: the child could not be run.
pub fn load_bounded(bytes: &[u8], limits: Limits) -> Result<Result<Program, String>> {
    let bound = limits.compile_timeout;
    load_bounded_with(bytes, limits, bound, COMPILE_MEMORY_MIB)
}

/// [`load_bounded`] with these bounds on the compiling child.
pub fn load_bounded_with(
    bytes: &[u8],
    limits: Limits,
    bound: Duration,
    memory_mib: u64,
) -> Result<Result<Program, String>> {
    if let Err(line) = compile_bounded(bytes, bound, memory_mib)? {
        return Ok(Err(line));
    }
    Ok(Sandbox::new(limits)
        .and_then(|s| s.load(bytes))
        .map_err(|e| e.to_string()))
}

/// A component file's bytes, its size checked before it is read: a file past
/// [`Limits::max_component_bytes`] is refused without reading it (nor more than the limit read
/// should it grow meanwhile).
pub fn read_component(path: &Path) -> Result<Vec<u8>> {
    let limit = Limits::default().max_component_bytes;
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let size = file
        .metadata()
        .with_context(|| format!("cannot read {}", path.display()))?
        .len();
    let too_big = |size: u64| {
        format!(
            "cannot read {}: {size} bytes, more than the {limit}-byte limit on a component",
            path.display()
        )
    };
    if size > limit as u64 {
        bail!(too_big(size));
    }
    let mut bytes = Vec::with_capacity(size as usize);
    file.take(limit as u64 + 1)
        .read_to_end(&mut bytes)
        .with_context(|| format!("cannot read {}", path.display()))?;
    if bytes.len() > limit {
        bail!(too_big(bytes.len() as u64));
    }
    Ok(bytes)
}

/// `hymes __compile <file> [--memory-mib N]`: cap this process's memory, compile and link the
/// component (`-`: the bytes on stdin, at most [`Limits::max_component_bytes`]); exit 0, or 1
/// with one line on stderr saying why not.
pub fn child(path: &Path, memory_mib: Option<u64>) -> ExitCode {
    if let Some(mib) = memory_mib
        && let Err(line) = cap_memory(mib)
    {
        eprintln!("{line}");
        return ExitCode::from(1);
    }
    let read = if path == Path::new("-") {
        read_stdin()
    } else {
        read_component(path)
    };
    let outcome = read.map_err(|e| format!("{e:#}")).and_then(|bytes| {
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

/// A component on stdin, within the size limit.
fn read_stdin() -> Result<Vec<u8>> {
    let limit = Limits::default().max_component_bytes;
    let mut bytes = Vec::new();
    std::io::stdin()
        .lock()
        .take(limit as u64 + 1)
        .read_to_end(&mut bytes)
        .context("cannot read the component on stdin")?;
    if bytes.len() > limit {
        bail!("the component on stdin is more than the {limit}-byte limit");
    }
    Ok(bytes)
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

/// Compile `bytes` in a child process of this executable (they go to it on its stdin), giving up
/// (and killing it) after `bound`, its memory capped at `memory_mib` MiB. `Ok(Ok(()))`: it
/// compiles; `Ok(Err(line))`: it does not, and why; `Err`: the child could not be run at all.
pub fn compile_bounded(
    bytes: &[u8],
    bound: Duration,
    memory_mib: u64,
) -> Result<Result<(), String>> {
    let exe =
        std::env::current_exe().context("cannot find this executable to compile in a child")?;
    let mut child = Command::new(exe)
        .arg("__compile")
        .arg("-")
        .arg("--memory-mib")
        .arg(memory_mib.to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .env("HYMES_LOG", "error")
        .spawn()
        .context("cannot start a child process to compile the program")?;
    let started = Instant::now();
    if let Some(mut input) = child.stdin.take() {
        // The child reads everything before it compiles; should it die first (its memory cap),
        // the write fails and its exit says why.
        let _ = std::io::Write::write_all(&mut input, bytes);
    }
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
