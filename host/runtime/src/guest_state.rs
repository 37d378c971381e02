//! What a store carries for one program: the memory limiter and the log the program wrote.

use wasmtime::ResourceLimiter;

use crate::bindings::{v0_1_0, v0_2_0};

/// Most core instances, tables and memories a component may create (a Rust program needs a few).
const MAX_INSTANCES: usize = 64;
const MAX_TABLES: usize = 64;
const MAX_MEMORIES: usize = 8;
/// Most elements of any table (function pointers of the program).
const MAX_TABLE_ELEMENTS: usize = 100_000;

/// A line the program logged.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LogLine {
    pub level: LogLevel,
    pub message: String,
}

/// Severity of a [`LogLine`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum LogLevel {
    Debug,
    Info,
    Warn,
    Error,
}

/// Bounds linear memory and remembers whether a call hit the bound.
#[derive(Debug)]
pub(crate) struct Limiter {
    pub(crate) cap_bytes: usize,
    /// Bytes of linear memory now in use, over all memories.
    pub(crate) current_bytes: usize,
    /// Set when a growth past the cap was refused.
    pub(crate) hit: bool,
}

impl ResourceLimiter for Limiter {
    fn memory_growing(
        &mut self,
        current: usize,
        desired: usize,
        _maximum: Option<usize>,
    ) -> wasmtime::Result<bool> {
        let next = self.current_bytes - current.min(self.current_bytes) + desired;
        if next > self.cap_bytes {
            self.hit = true;
            // Trap at once: a refused grow would let the guest's allocator abort with a less
            // telling `unreachable`.
            return Err(wasmtime::format_err!(
                "memory limit of {} bytes",
                self.cap_bytes
            ));
        }
        self.current_bytes = next;
        Ok(true)
    }

    fn table_growing(
        &mut self,
        _current: usize,
        desired: usize,
        _maximum: Option<usize>,
    ) -> wasmtime::Result<bool> {
        Ok(desired <= MAX_TABLE_ELEMENTS)
    }

    fn instances(&self) -> usize {
        MAX_INSTANCES
    }

    fn tables(&self) -> usize {
        MAX_TABLES
    }

    fn memories(&self) -> usize {
        MAX_MEMORIES
    }
}

/// The data of a program's store.
#[derive(Debug)]
pub(crate) struct GuestState {
    pub(crate) limiter: Limiter,
    pub(crate) logs: Vec<LogLine>,
    pub(crate) logs_dropped: usize,
    pub(crate) max_log_lines: usize,
    pub(crate) max_log_bytes: usize,
    /// State of the deterministic `wasi:random` stream, reset before every call.
    pub(crate) random: u64,
    /// Calls made on this store.
    pub(crate) calls: u64,
}

/// Seed of the deterministic random stream.
pub(crate) const RANDOM_SEED: u64 = 0x6879_6d65_735f_7631;

impl GuestState {
    pub(crate) fn new(memory_cap: usize, max_log_lines: usize, max_log_bytes: usize) -> Self {
        GuestState {
            limiter: Limiter {
                cap_bytes: memory_cap,
                current_bytes: 0,
                hit: false,
            },
            logs: Vec::new(),
            logs_dropped: 0,
            max_log_lines,
            max_log_bytes,
            random: RANDOM_SEED,
            calls: 0,
        }
    }

    /// SplitMix64: the next value of the deterministic random stream.
    pub(crate) fn next_random(&mut self) -> u64 {
        self.random = self.random.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.random;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
}

impl GuestState {
    /// A line the program logs, truncated to the byte cap; dropped past the line cap.
    fn push_log(&mut self, level: LogLevel, mut message: String) {
        if self.logs.len() >= self.max_log_lines {
            self.logs_dropped += 1;
            return;
        }
        if message.len() > self.max_log_bytes {
            let mut end = self.max_log_bytes;
            while !message.is_char_boundary(end) {
                end -= 1;
            }
            message.truncate(end);
            message.push_str("...");
        }
        self.logs.push(LogLine { level, message });
    }
}

/// Each supported version's `host` interface: the same log.
macro_rules! host_interface {
    ($($version:ident),*) => {$(
        impl $version::hymes::program::types::Host for GuestState {}

        impl $version::hymes::program::host::Host for GuestState {
            fn log(&mut self, level: $version::hymes::program::host::Level, message: String) {
                use $version::hymes::program::host::Level;
                let level = match level {
                    Level::Debug => LogLevel::Debug,
                    Level::Info => LogLevel::Info,
                    Level::Warn => LogLevel::Warn,
                    Level::Error => LogLevel::Error,
                };
                self.push_log(level, message);
            }
        }
    )*};
}

host_interface!(v0_1_0, v0_2_0);
