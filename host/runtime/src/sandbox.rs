//! The sandbox: one wasmtime engine configured for untrusted programs, and the linker that grants
//! them nothing but `hymes:program/host`.
//!
//! | bound          | mechanism                                   | error                       |
//! |----------------|---------------------------------------------|-----------------------------|
//! | instructions   | fuel, reset before every call (deterministic) | [`ProgramError::OutOfFuel`]   |
//! | wall clock     | epoch interruption, a 1 ms ticker thread     | [`ProgramError::Deadline`]    |
//! | linear memory  | a [`wasmtime::ResourceLimiter`]              | [`ProgramError::MemoryLimit`] |
//! | stack          | `Config::max_wasm_stack`                     | [`ProgramError::StackOverflow`] |
//! | output size    | caps checked on every returned list/string, and on each value in all | [`ProgramError::InvalidOutput`] |
//! | authority      | no WASI at all: an unknown import is refused | [`ProgramError::ForbiddenImport`] |
//! | episode        | fuel and wall time of one instance's calls   | [`ProgramError::EpisodeFuel`], [`ProgramError::EpisodeDeadline`] |
//!
//! Floats are NaN-canonicalised and relaxed SIMD is lowered deterministically, so a program
//! computes the same bits on every machine (the README's sandbox table reviews each wasm feature).

use std::sync::mpsc;
use std::time::{Duration, Instant};

use wasmtime::component::{Component, Linker};
use wasmtime::{Config, Engine, StoreContextMut};

use crate::cache::{CacheKey, CodeCache};
use crate::guest_state::GuestState;
use crate::interface::inspect;
use crate::limits::{LOG_FUEL_PER_BYTE, RANDOM_FUEL_PER_BYTE};
use crate::versions::{v0_1_0, v0_2_0, v0_3_0, v0_4_0};
use crate::{Limits, Program, ProgramError};

/// Epoch tick: the resolution of the wall-clock deadline.
pub(crate) const EPOCH_TICK: Duration = Duration::from_millis(1);

/// A configured engine and linker; load any number of programs from it.
#[derive(Clone)]
pub struct Sandbox {
    engine: Engine,
    linker: Linker<GuestState>,
    limits: Limits,
}

impl std::fmt::Debug for Sandbox {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sandbox")
            .field("limits", &self.limits)
            .finish_non_exhaustive()
    }
}

impl Sandbox {
    /// A sandbox with these limits.
    pub fn new(limits: Limits) -> Result<Sandbox, ProgramError> {
        let mut config = Config::new();
        config
            .consume_fuel(true)
            .epoch_interruption(true)
            .max_wasm_stack(limits.stack_bytes)
            .cranelift_nan_canonicalization(true)
            // Relaxed SIMD lowered natively answers by CPU (a NaN truncated: i32::MIN on x86-64,
            // 0 on AArch64); its deterministic lowering answers as the strict instructions do.
            .relaxed_simd_deterministic(true)
            .wasm_component_model(true);
        let engine = Engine::new(&config).map_err(|e| ProgramError::Compile {
            reason: format!("cannot configure the engine: {e}"),
        })?;
        start_epoch_ticker(&engine)?;

        let mut linker = Linker::new(&engine);
        add_host(&mut linker)
            .and_then(|()| add_deterministic_random(&mut linker))
            .map_err(|e| ProgramError::Compile {
                reason: format!("cannot link host functions: {e}"),
            })?;
        Ok(Sandbox {
            engine,
            linker,
            limits,
        })
    }

    /// The limits programs from this sandbox run under.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Compile, inspect and pre-instantiate a component from its bytes. Nothing of the program runs.
    pub fn load(&self, bytes: &[u8]) -> Result<Program, ProgramError> {
        self.precheck(bytes)?;
        let component = self.compile(bytes)?;
        self.finish(component)
    }

    /// [`Sandbox::load`] through `cache`: a hit deserializes the code compiled before (nothing is
    /// compiled); a miss compiles here and writes the entry (a write that fails is only a warning).
    pub fn load_cached(&self, bytes: &[u8], cache: &CodeCache) -> Result<Program, ProgramError> {
        self.precheck(bytes)?;
        let key = self.cache_key(bytes);
        if let Some(program) = self.cached(&key, cache)? {
            return Ok(program);
        }
        let component = self.compile(bytes)?;
        let program = self.finish(component.clone())?;
        match component.serialize() {
            Ok(code) => {
                if let Err(e) = cache.put(&key, &code) {
                    tracing::warn!("{e}");
                }
            }
            Err(e) => tracing::warn!("cannot serialize compiled code: {}", one_line(&e)),
        }
        Ok(program)
    }

    /// [`Sandbox::load_cached`] through the user's cache ([`CodeCache::from_env`]) when it is on
    /// and usable, else [`Sandbox::load`]: for a caller that only reads a program's interface of
    /// a component it trusts to compile (one a bounded compile already took), which a Python
    /// program's 40 MiB of code would otherwise cost seconds of compiling again.
    pub fn load_through_user_cache(&self, bytes: &[u8]) -> Result<Program, ProgramError> {
        match CodeCache::from_env() {
            Ok(Some(cache)) => self.load_cached(bytes, &cache),
            _ => self.load(bytes),
        }
    }

    /// The program from `cache` alone: `Ok(None)` on a miss (nothing compiled). The bytes get the
    /// same checks as [`Sandbox::load`]'s before the cache is looked at, and the program the same
    /// inspection and linking after.
    pub fn load_from_cache(
        &self,
        bytes: &[u8],
        cache: &CodeCache,
    ) -> Result<Option<Program>, ProgramError> {
        self.precheck(bytes)?;
        self.cached(&self.cache_key(bytes), cache)
    }

    /// `key`'s program from `cache`, if it has a usable entry.
    fn cached(&self, key: &CacheKey, cache: &CodeCache) -> Result<Option<Program>, ProgramError> {
        let Some(entry) = cache.get(key) else {
            return Ok(None);
        };
        // SAFETY: `entry` is a file this cache wrote (in a directory only this user can write,
        // `cache` refuses any other) from `Component::serialize` of these very bytes under an
        // engine of the same configuration (both are in the key), and its digest was checked
        // just now, so it is whole. Entries are replaced by renaming a new file into place and
        // never written in place, so the file wasmtime maps stays as it was read (a
        // replacement between the check and the map is another whole entry of the same key); and
        // what is mapped is the file that was checked, held open since, not the path.
        // wasmtime checks its own version and the engine's settings again before using it.
        #[allow(unsafe_code)]
        let component = unsafe { entry.deserialize(&self.engine) };
        match component {
            Ok(component) => {
                cache.hit(key);
                self.finish(component).map(Some)
            }
            Err(e) => {
                cache.discard(key, &one_line(&e));
                cache.miss(key);
                Ok(None)
            }
        }
    }

    /// Compile `bytes` (the same checks, inspection and linking as [`Sandbox::load`]) and write
    /// the code to `cache`, instantiating nothing: what a compiling child process does.
    pub fn precompile_into(&self, bytes: &[u8], cache: &CodeCache) -> Result<(), ProgramError> {
        self.precheck(bytes)?;
        let component = self.compile(bytes)?;
        let code = component.serialize().map_err(|e| ProgramError::Compile {
            reason: format!("cannot serialize the compiled code: {}", one_line(&e)),
        })?;
        self.finish(component)?;
        cache
            .put(&self.cache_key(bytes), &code)
            .map_err(|e| ProgramError::Compile {
                reason: e.to_string(),
            })
    }

    /// The key of `bytes`' compiled code under this sandbox's engine.
    pub fn cache_key(&self, bytes: &[u8]) -> CacheKey {
        CacheKey::new(&self.engine, bytes)
    }

    /// What is refused before compiling: not WebAssembly, too big, a core module.
    fn precheck(&self, bytes: &[u8]) -> Result<(), ProgramError> {
        if !bytes.starts_with(b"\0asm") {
            return Err(ProgramError::Malformed {
                reason: "not a WebAssembly binary (no \\0asm header)".into(),
            });
        }
        if bytes.len() > self.limits.max_component_bytes {
            return Err(ProgramError::Malformed {
                reason: format!(
                    "{} bytes, more than the {}-byte limit",
                    bytes.len(),
                    self.limits.max_component_bytes
                ),
            });
        }
        // A core module has layer 0 in bytes 6..8; a component has layer 1.
        if bytes.get(6..8) == Some(&[0, 0]) {
            return Err(ProgramError::Malformed {
                reason: "this is a core WebAssembly module, not a component; build programs for \
                         wasm32-wasip2 (`hymes build`)"
                    .into(),
            });
        }
        Ok(())
    }

    /// Inspect and pre-instantiate a compiled component.
    fn finish(&self, component: Component) -> Result<Program, ProgramError> {
        let info = inspect(&self.engine, &component)?;
        // Every import passed the allow-list; std's plumbing among them gets stubs that trap.
        let mut linker = self.linker.clone();
        linker
            .define_unknown_imports_as_traps(&component)
            .map_err(|e| ProgramError::Compile {
                reason: format!("cannot link the program: {}", one_line(&e)),
            })?;
        let pre = linker
            .instantiate_pre(&component)
            .map_err(|e| ProgramError::Compile {
                reason: format!("cannot link the program: {}", one_line(&e)),
            })?;
        Program::new(
            self.engine.clone(),
            pre,
            component,
            info,
            self.limits.clone(),
        )
    }

    /// Compile on a helper thread and give up waiting after the compile timeout. A compile that
    /// overruns keeps its thread until it finishes; the command-line program exits instead.
    fn compile(&self, bytes: &[u8]) -> Result<Component, ProgramError> {
        let (tx, rx) = mpsc::channel();
        let engine = self.engine.clone();
        let owned = bytes.to_vec();
        let started = Instant::now();
        std::thread::Builder::new()
            .name("hymes-compile".into())
            .spawn(move || {
                // The receiver may be gone after a timeout; nothing is lost then.
                let _ = tx.send(Component::new(&engine, &owned));
            })
            .map_err(|e| ProgramError::Compile {
                reason: format!("cannot start compiling: {e}"),
            })?;
        match rx.recv_timeout(self.limits.compile_timeout) {
            Ok(Ok(component)) => Ok(component),
            // The system refusing memory (or another resource) is not the component's shape.
            Ok(Err(e)) if refused_resources(&e) => Err(ProgramError::Compile {
                reason: format!("the system refused resources: {}", one_line(&e)),
            }),
            Ok(Err(e)) => Err(ProgramError::Malformed {
                reason: one_line(&e),
            }),
            Err(_) => Err(ProgramError::Compile {
                reason: format!(
                    "compiling took longer than {:?} (gave up after {:?})",
                    self.limits.compile_timeout,
                    started.elapsed()
                ),
            }),
        }
    }
}

/// Whether a compile error is the operating system's refusal (out of memory under a cap, say)
/// rather than something wrong with the component: an I/O error among its causes, or an OS
/// error code in its text (wasmtime passes some on as text).
fn refused_resources(e: &wasmtime::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>().is_some() || c.to_string().contains("(os error ")
    })
}

/// wasmtime errors carry a chain of causes and a wasm backtrace; a user wants the causes on one
/// line (the backtrace goes to the debug log).
pub(crate) fn one_line(e: &wasmtime::Error) -> String {
    let mut parts = Vec::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if text.starts_with("error while executing at wasm backtrace") {
            tracing::debug!("{text}");
            continue;
        }
        parts.push(text.replace('\n', " "));
    }
    parts.join(": ")
}

/// Take `fuel` from the calling program's budget, for work the host does on its behalf. At zero
/// the program traps out of fuel at its next instruction count, as if it had done the work itself.
fn charge(store: &mut StoreContextMut<'_, GuestState>, fuel: u64) -> wasmtime::Result<()> {
    let left = store.get_fuel()?;
    store.set_fuel(left.saturating_sub(fuel))
}

/// Every supported version's `hymes:program/host` (their import names differ by version): the
/// log, each line's bytes charged as fuel ([`LOG_FUEL_PER_BYTE`]).
fn add_host(linker: &mut Linker<GuestState>) -> wasmtime::Result<()> {
    macro_rules! host {
        ($($version:ident => $number:literal),*) => {$(
            // The types interface has no functions; a program importing it gets an empty instance.
            linker.instance(concat!("hymes:program/types@", $number))?;
            linker.instance(concat!("hymes:program/host@", $number))?.func_wrap(
                "log",
                |mut store: StoreContextMut<'_, GuestState>,
                 (level, message): ($version::hymes::program::host::Level, String)| {
                    let bytes = u64::try_from(message.len()).unwrap_or(u64::MAX);
                    charge(&mut store, bytes.saturating_mul(LOG_FUEL_PER_BYTE))?;
                    store.data_mut().push_log(level.into(), &message);
                    Ok(())
                },
            )?;
        )*};
    }
    host!(
        v0_1_0 => "0.1.0",
        v0_2_0 => "0.2.0",
        v0_3_0 => "0.3.0",
        v0_4_0 => "0.4.0"
    );
    Ok(())
}

/// Most bytes one `get-random-bytes` call may ask for.
const MAX_RANDOM_BYTES: u64 = 1 << 20;

/// `wasi:random` as a deterministic stream (see [`crate::interface::Grant::Deterministic`]).
fn add_deterministic_random(linker: &mut Linker<GuestState>) -> wasmtime::Result<()> {
    let version = "0.2.6";
    for iface in crate::interface::RANDOM {
        let mut instance = linker.instance(&format!("{iface}@{version}"))?;
        match *iface {
            "wasi:random/insecure-seed" => {
                instance.func_wrap("insecure-seed", |mut store, (): ()| {
                    let s = store.data_mut();
                    Ok(((s.next_random(), s.next_random()),))
                })?;
            }
            _ => {
                let (bytes_fn, u64_fn) = if *iface == "wasi:random/random" {
                    ("get-random-bytes", "get-random-u64")
                } else {
                    ("get-insecure-random-bytes", "get-insecure-random-u64")
                };
                instance.func_wrap(bytes_fn, |mut store, (len,): (u64,)| {
                    if len > MAX_RANDOM_BYTES {
                        wasmtime::bail!(
                            "asked for {len} random bytes, more than {MAX_RANDOM_BYTES}"
                        );
                    }
                    charge(&mut store, len.saturating_mul(RANDOM_FUEL_PER_BYTE))?;
                    let s = store.data_mut();
                    let bytes: Vec<u8> = (0..len).map(|_| s.next_random() as u8).collect();
                    Ok((bytes,))
                })?;
                instance.func_wrap(u64_fn, |mut store, (): ()| {
                    Ok((store.data_mut().next_random(),))
                })?;
            }
        }
    }
    Ok(())
}

/// Advance the engine's epoch every [`EPOCH_TICK`] until the engine is dropped. Without the
/// ticker no deadline would ever fire, so a sandbox that cannot start it is not made.
fn start_epoch_ticker(engine: &Engine) -> Result<(), ProgramError> {
    start_ticker_with(
        engine,
        std::thread::Builder::new().name("hymes-epoch".into()),
    )
}

fn start_ticker_with(engine: &Engine, thread: std::thread::Builder) -> Result<(), ProgramError> {
    let weak = engine.weak();
    thread
        .spawn(move || {
            while let Some(engine) = weak.upgrade() {
                engine.increment_epoch();
                drop(engine);
                std::thread::sleep(EPOCH_TICK);
            }
        })
        .map(drop)
        .map_err(|e| ProgramError::Compile {
            reason: format!("cannot start the epoch ticker, so no deadline could fire: {e}"),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ticker_that_cannot_start_is_an_error() {
        let engine = Engine::new(Config::new().epoch_interruption(true)).unwrap();
        // A stack no thread can have: the spawn fails, as it would out of threads or memory.
        let e = start_ticker_with(&engine, std::thread::Builder::new().stack_size(usize::MAX))
            .unwrap_err();
        assert!(
            e.to_string()
                .starts_with("cannot compile the program: cannot start the epoch ticker"),
            "{e}"
        );
    }

    #[test]
    fn code_wasmtime_refuses_is_discarded_and_compiled_anew() {
        let dir = std::env::temp_dir().join(format!("hymes-refused-code-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cache = CodeCache::open(&dir).unwrap();
        let sandbox = Sandbox::new(Limits::default()).unwrap();
        let bytes = hymes_tests::fixtures().bytes("counting");
        // A whole entry (its digest holds) whose code is no compiled component.
        cache
            .put(&sandbox.cache_key(&bytes), b"\x7fELF not code")
            .unwrap();
        sandbox.load_cached(&bytes, &cache).unwrap();
        let stats = cache.stats();
        assert_eq!((stats.hits, stats.misses, stats.discarded), (0, 1, 1));
        assert_eq!(stats.written, 2);
        sandbox.load_cached(&bytes, &cache).unwrap();
        assert_eq!(cache.stats().hits, 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_os_refusal_is_told_apart_from_a_malformed_component() {
        let io = wasmtime::Error::from(std::io::Error::from_raw_os_error(12))
            .context("Cannot allocate buffer");
        assert!(refused_resources(&io));
        let text = wasmtime::Error::msg(
            "mmap failed to allocate 0xc2000 bytes: Cannot allocate memory (os error 12)",
        );
        assert!(refused_resources(&text));
        let malformed = wasmtime::Error::msg("unexpected end-of-file (at offset 0x8)")
            .context("failed to parse WebAssembly module");
        assert!(!refused_resources(&malformed));
    }
}
