//! # hymes-runtime: the sandboxed program host
//!
//! A hymes memory program is untrusted code written by a coding agent. It arrives as a WebAssembly
//! component implementing `hymes:program` (see `wit/`), and this crate runs it so that it can do
//! nothing but compute its answer: no files, sockets, clocks or entropy; a deterministic fuel
//! budget, a wall-clock deadline, a memory cap and a stack cap on every call; every list and string
//! it returns checked against caps; NaN and infinity refused.
//!
//! ```no_run
//! use hymes_runtime::{Limits, Sandbox};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let sandbox = Sandbox::new(Limits::default())?;
//! let mut program = sandbox.load(&std::fs::read("counting.wasm")?)?;
//! # let observation: hymes_runtime::types::Observation = todo!();
//! let memory = program.init("press the button twice", &observation)?;
//! println!("{} stages", memory.plan.len());
//! let constraint = program.select(&observation, "press the button twice")?;
//! # Ok(()) }
//! ```
//!
//! Memory lives on the host ([`Program::memory`]): `init` sets it, `update` replaces it, and each
//! call hands the guest what it needs of it (interface 0.1.0: all of it, every call; 0.2.0 and
//! newer: what changed since the guest last saw it). A trap loses nothing: the next call (on a fresh store)
//! sends everything again and carries on.

mod cache;
mod error;
mod footprint;
#[doc(hidden)]
pub mod fuzzing;
mod guest_state;
mod interface;
mod limits;
mod program;
mod sandbox;
pub mod smoke;
mod text;
pub mod types;
mod validate;
mod versions;

pub use cache::{CACHE_DIR_ENV, CacheError, CacheKey, CacheStats, CodeCache, NO_CACHE_ENV};
pub use error::ProgramError;
pub use guest_state::{LogLevel, LogLine};
pub use interface::{
    Grant, PACKAGE, ProgramInfo, SUPPORTED, Version, grant, is_supported_by, supported_list,
};
pub use limits::{LOG_FUEL_PER_BYTE, Limits, RANDOM_FUEL_PER_BYTE, RESULT_FUEL_PER_BYTE};
pub use program::{CallStats, EpisodeUse, Program};
pub use sandbox::Sandbox;
pub use validate::{MAX_MAGNITUDE, MAX_POSITION_M, MAX_RADIUS_M, MAX_VOTE_WINDOW, MAX_WEIGHT};

/// A panic hook in the SDK logs the panic message with this prefix at error level; the host reads
/// it back into [`ProgramError::Panic`].
pub const PANIC_LOG_PREFIX: &str = "panic: ";
