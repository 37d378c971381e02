//! What a store carries for one program: the memory limiter and the log the program wrote.

use wasmtime::ResourceLimiter;

/// Most core instances, tables and memories a component may create (a Rust program needs a few).
const MAX_INSTANCES: usize = 64;
const MAX_TABLES: usize = 64;
const MAX_MEMORIES: usize = 8;
/// Most elements of any table (function pointers of the program).
const MAX_TABLE_ELEMENTS: usize = 100_000;
/// What one table element costs the host (a pointer): tables count against the memory cap too.
pub(crate) const TABLE_ELEMENT_BYTES: usize = 8;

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

/// Bounds what a store holds, linear memories and tables together, and remembers whether a call
/// hit the bound.
///
/// wasmtime asks before each growth and tells only of failures (`*_grow_failed`), so the limiter
/// counts a growth when it allows it and takes it back when wasmtime then fails it. A growth past
/// the memory's (or table's) own declared maximum is refused here, before it is counted: wasmtime
/// would refuse it right after asking.
#[derive(Debug)]
pub(crate) struct Limiter {
    pub(crate) cap_bytes: usize,
    /// Bytes now in use: every linear memory and every table (elements x [`TABLE_ELEMENT_BYTES`]).
    pub(crate) current_bytes: usize,
    /// Set when a growth past the cap was refused.
    pub(crate) hit: bool,
    /// Bytes the last allowed memory growth added, until wasmtime fails it (then taken back).
    pending_memory: usize,
}

impl Limiter {
    pub(crate) fn new(cap_bytes: usize) -> Self {
        Limiter {
            cap_bytes,
            current_bytes: 0,
            hit: false,
            pending_memory: 0,
        }
    }

    /// Count a growth of `current` to `desired` bytes, or trap past the cap.
    fn grow(&mut self, current: usize, desired: usize) -> wasmtime::Result<usize> {
        let added = desired.saturating_sub(current);
        let next = self.current_bytes.saturating_add(added);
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
        Ok(added)
    }
}

impl ResourceLimiter for Limiter {
    fn memory_growing(
        &mut self,
        current: usize,
        desired: usize,
        maximum: Option<usize>,
    ) -> wasmtime::Result<bool> {
        self.pending_memory = 0;
        if maximum.is_some_and(|m| desired > m) {
            return Ok(false);
        }
        self.pending_memory = self.grow(current, desired)?;
        Ok(true)
    }

    fn memory_grow_failed(&mut self, error: wasmtime::Error) -> wasmtime::Result<()> {
        // wasmtime fails a growth past the memory type's limits without asking first: then
        // nothing was counted for it.
        if !error.to_string().contains("memory type's limits") {
            self.current_bytes = self.current_bytes.saturating_sub(self.pending_memory);
        }
        self.pending_memory = 0;
        Ok(())
    }

    fn table_growing(
        &mut self,
        current: usize,
        desired: usize,
        maximum: Option<usize>,
    ) -> wasmtime::Result<bool> {
        if desired > MAX_TABLE_ELEMENTS || maximum.is_some_and(|m| desired > m) {
            return Ok(false);
        }
        // Past the checks above wasmtime fails a table growth only before asking: what is
        // counted here stays.
        self.grow(
            current.saturating_mul(TABLE_ELEMENT_BYTES),
            desired.saturating_mul(TABLE_ELEMENT_BYTES),
        )?;
        Ok(true)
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
            limiter: Limiter::new(memory_cap),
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
    /// A line the program logs, cut to the byte cap and escaped ([`crate::text::bounded`]: a
    /// fresh allocation of its own size, so a cut line keeps none of the program's megabytes);
    /// dropped past the line cap.
    pub(crate) fn push_log(&mut self, level: LogLevel, message: &str) {
        if self.logs.len() >= self.max_log_lines {
            self.logs_dropped += 1;
            return;
        }
        let message = if crate::text::is_clean(message, self.max_log_bytes) {
            message.to_string()
        } else {
            crate::text::bounded(message, self.max_log_bytes)
        };
        self.logs.push(LogLine { level, message });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAGE: usize = 64 << 10;

    #[test]
    fn tables_count_against_the_memory_cap() {
        let mut limiter = Limiter::new(16 * PAGE);
        assert!(limiter.memory_growing(0, 8 * PAGE, None).unwrap());
        // 80,000 elements are 640,000 bytes: with the 512 KiB memory, past the 1 MiB cap.
        assert!(limiter.table_growing(0, 80_000, None).is_err());
        assert!(limiter.hit);
        assert_eq!(limiter.current_bytes, 8 * PAGE);
        assert!(limiter.table_growing(0, 1000, None).unwrap());
        assert_eq!(limiter.current_bytes, 8 * PAGE + 1000 * TABLE_ELEMENT_BYTES);
        assert!(
            !limiter
                .table_growing(0, MAX_TABLE_ELEMENTS + 1, None)
                .unwrap()
        );
    }

    #[test]
    fn a_growth_wasmtime_refuses_is_not_counted() {
        let mut limiter = Limiter::new(16 * PAGE);
        assert!(limiter.memory_growing(0, 2 * PAGE, Some(4 * PAGE)).unwrap());
        // Past the memory's own maximum: refused before it is counted (wasmtime refuses it too).
        assert!(
            !limiter
                .memory_growing(2 * PAGE, 8 * PAGE, Some(4 * PAGE))
                .unwrap()
        );
        assert_eq!(limiter.current_bytes, 2 * PAGE);
        // Allowed here, then failed by wasmtime (the system refused the pages): taken back.
        assert!(limiter.memory_growing(2 * PAGE, 4 * PAGE, None).unwrap());
        limiter
            .memory_grow_failed(wasmtime::format_err!(
                "Cannot allocate memory (os error 12)"
            ))
            .unwrap();
        assert_eq!(limiter.current_bytes, 2 * PAGE);
        // A failure wasmtime reports without asking first takes nothing back.
        assert!(limiter.memory_growing(2 * PAGE, 3 * PAGE, None).unwrap());
        limiter
            .memory_grow_failed(wasmtime::format_err!(
                "memory growth exceeds memory type's limits"
            ))
            .unwrap();
        assert_eq!(limiter.current_bytes, 3 * PAGE);
        // Growing the cap full, then one page more, is the limit.
        assert!(limiter.memory_growing(3 * PAGE, 16 * PAGE, None).unwrap());
        assert!(limiter.memory_growing(16 * PAGE, 17 * PAGE, None).is_err());
        assert!(limiter.hit);
    }

    #[test]
    fn a_cut_log_line_keeps_no_more_than_its_bytes() {
        let mut state = GuestState::new(PAGE, 2, 100);
        let long = format!("::error::{}", "\x1b".repeat(4 << 20));
        state.push_log(LogLevel::Warn, &long);
        state.push_log(LogLevel::Info, "fine");
        state.push_log(LogLevel::Info, "dropped");
        assert_eq!(state.logs.len(), 2);
        assert_eq!(state.logs_dropped, 1);
        let line = &state.logs[0].message;
        assert!(line.starts_with("\\u{3a}:error::\\u{1b}"), "{line}");
        assert!(line.ends_with(" bytes cut)"), "{line}");
        assert!(line.capacity() <= 256, "{}", line.capacity());
        assert_eq!(state.logs[1].message, "fine");
    }
}
