//! Compiling an untrusted component in a child process with a wall-clock and a memory bound, once.
//!
//! Compiling can hang or blow up on hostile input (not a wasmtime vulnerability class, a cost
//! one). Every command that loads a program (`check`, `run`, `bench`, `validate` and its
//! `--reference`, `replay`, `inspect`) does it through [`load_bounded`]: the file's size checked
//! before it is read ([`read_component`]), then the code looked up in the compiled-code cache
//! ([`CodeCache`], keyed by the bytes' sha256 and the engine's configuration). On a miss the bytes
//! are compiled in a child (`hymes __compile -`, hidden, given exactly those bytes on its stdin),
//! killed when it overruns the time bound and unable to take more memory than the memory bound
//! (on Unix: `RLIMIT_DATA`, which counts the heap and private writable mappings; a typical program
//! compiles in under 32 MiB), so a hostile candidate costs at most the bounds and cannot take the
//! validating process or machine down. The child writes the code into the cache (a private
//! temporary one when the user's is off or refused) and this process loads it from there: the
//! entry's key is the sha256 of the bytes this process read and checked, so the code it runs is
//! the code of exactly those bytes, compiled once. A cache hit compiles nothing, so it has nothing
//! for the bounds to bound.

use std::io::Read;
use std::path::Path;
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use hymes_runtime::{CodeCache, Limits, Program, Sandbox};

/// Default bound on the memory a compiling child may take, MiB (Unix; a typical program compiles
/// in under 32).
pub const COMPILE_MEMORY_MIB: u64 = 1024;

/// Load an untrusted component from its bytes: from the compiled-code cache, or compiled in a
/// bounded child process (the default bounds: [`Limits::compile_timeout`], [`COMPILE_MEMORY_MIB`])
/// and loaded from what it wrote, so a component that hangs or blows up the compiler costs the
/// bounds, not this process. `Ok(Err(line))`: it does not load, and why (one line); `Err`: the
/// child could not be run.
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
    let sandbox = match Sandbox::new(limits) {
        Ok(s) => s,
        Err(e) => return Ok(Err(e.to_string())),
    };
    let cache = user_cache()?;
    match sandbox.load_from_cache(bytes, &cache) {
        Ok(Some(program)) => return Ok(Ok(program)),
        Ok(None) => {}
        Err(e) => return Ok(Err(e.to_string())),
    }
    if let Err(line) = compile_bounded(bytes, bound, memory_mib, Some(cache.dir()))? {
        return Ok(Err(line));
    }
    Ok(match sandbox.load_from_cache(bytes, &cache) {
        Ok(Some(program)) => Ok(program),
        Ok(None) => Err(format!(
            "cannot compile the program: the compiling child left no usable code in {}",
            cache.dir().display()
        )),
        Err(e) => Err(e.to_string()),
    })
}

/// The user's compiled-code cache ([`CodeCache::from_env`]); when it is off, or refused (said
/// once, as a warning), a private temporary one that only carries the child's code here.
fn user_cache() -> Result<CodeCache> {
    match CodeCache::from_env() {
        Ok(Some(cache)) => return Ok(cache),
        Ok(None) => {}
        Err(e) => tracing::warn!("{e}; compiling without the cache"),
    }
    CodeCache::temporary().context("cannot compile the program")
}

/// A component file's bytes, its size checked before it is read: a file past
/// [`Limits::max_component_bytes`] is refused without reading it (nor more than the limit read
/// should it grow meanwhile).
pub fn read_component(path: &Path) -> Result<Vec<u8>> {
    if let Some(text) = path.to_str()
        && hymes_registry::Reference::is_oci(text)
    {
        return crate::registry_cmd::fetch_program(text);
    }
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

/// `hymes __compile <file> [--memory-mib N] [--cache-dir D]`: cap this process's memory, compile
/// and link the component (`-`: the bytes on stdin, at most [`Limits::max_component_bytes`]) and,
/// with a cache directory, write its code there; exit 0, or 1 with one line on stderr saying why
/// not.
pub fn child(path: &Path, memory_mib: Option<u64>, cache_dir: Option<&Path>) -> ExitCode {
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
        // The parent bounds this process's wall time (it kills it past its bound, which may be
        // more than the default 30 s: `validate --compile-timeout`, `hymes build`'s compile of a
        // Python component on a loaded machine), so the sandbox's own bound must not cut it
        // shorter.
        let limits = Limits {
            compile_timeout: CHILD_COMPILE_BOUND,
            ..Limits::default()
        };
        let sandbox = Sandbox::new(limits).map_err(|e| e.to_string())?;
        match cache_dir {
            Some(dir) => {
                let cache =
                    CodeCache::open(dir).map_err(|e| format!("cannot compile the program: {e}"))?;
                sandbox.precompile_into(&bytes, &cache)
            }
            None => sandbox.load(&bytes).map(drop),
        }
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

/// The compiling child's own bound on compiling: far past any parent's (the parent's is the one
/// that holds).
const CHILD_COMPILE_BOUND: Duration = Duration::from_secs(24 * 3600);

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
/// (and killing it) after `bound`, its memory capped at `memory_mib` MiB; with `cache_dir`, the
/// child writes the code into that [`CodeCache`]. `Ok(Ok(()))`: it compiles; `Ok(Err(line))`: it
/// does not, and why; `Err`: the child could not be run at all.
pub fn compile_bounded(
    bytes: &[u8],
    bound: Duration,
    memory_mib: u64,
    cache_dir: Option<&Path>,
) -> Result<Result<(), String>> {
    let exe =
        std::env::current_exe().context("cannot find this executable to compile in a child")?;
    let mut command = Command::new(exe);
    command
        .arg("__compile")
        .arg("-")
        .arg("--memory-mib")
        .arg(memory_mib.to_string());
    if let Some(dir) = cache_dir {
        command.arg("--cache-dir").arg(dir);
    }
    let mut child = command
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

/// [`load_bounded_with`] as hymes-eval's [`hymes_eval::Compiler`]: the bytes compiled in a child
/// process under a time bound (`None`: the limits' [`Limits::compile_timeout`]) and a memory
/// bound, MiB.
#[derive(Debug, Clone, Copy)]
pub struct ChildCompiler {
    pub bound: Option<Duration>,
    pub memory_mib: u64,
}

impl Default for ChildCompiler {
    fn default() -> ChildCompiler {
        ChildCompiler {
            bound: None,
            memory_mib: COMPILE_MEMORY_MIB,
        }
    }
}

impl hymes_eval::Compiler for ChildCompiler {
    fn compile(
        &self,
        bytes: &[u8],
        limits: Limits,
    ) -> Result<Result<Program, String>, hymes_eval::EvalError> {
        let bound = self.bound.unwrap_or(limits.compile_timeout);
        load_bounded_with(bytes, limits, bound, self.memory_mib)
            .map_err(|e| hymes_eval::EvalError::Compiler(format!("{e:#}")))
    }
}
