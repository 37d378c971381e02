//! The bounds every program call runs under. Each is configurable; the defaults suit a control
//! loop at 10-50 Hz with programs of a few hundred lines.

use std::time::Duration;

/// Per-call resource bounds and output caps.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Limits {
    /// Deterministic instruction budget of one call (wasmtime fuel, about one unit per instruction).
    pub fuel: u64,
    /// Wall-clock bound of one call, enforced with epoch interruption.
    pub deadline: Duration,
    /// Cap on the program's linear memory, bytes.
    pub memory_bytes: usize,
    /// Cap on the WebAssembly stack, bytes.
    pub stack_bytes: usize,
    /// Most entries of any list a program returns (stages, bindings, terms, ...).
    pub max_list_len: usize,
    /// Most bytes of any string a program returns.
    pub max_string_len: usize,
    /// Most log lines one call may write; the rest are counted and dropped.
    pub max_log_lines: usize,
    /// Wall-clock bound on compiling a component: compilation runs on a helper thread and `load`
    /// gives up waiting after this long (the thread finishes on its own; a command-line program
    /// exits instead). `hymes validate` also compiles each candidate in a child process first, killed
    /// past its bound.
    pub compile_timeout: Duration,
    /// Largest component file accepted, bytes.
    pub max_component_bytes: usize,
    /// Instantiate afresh for every call instead of only after a trap: slower, but a program
    /// cannot carry hidden state from one call to the next in statics.
    pub fresh_store_per_call: bool,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            fuel: 50_000_000,
            deadline: Duration::from_millis(200),
            memory_bytes: 64 << 20,
            stack_bytes: 512 << 10,
            max_list_len: 4096,
            max_string_len: 4096,
            max_log_lines: 64,
            compile_timeout: Duration::from_secs(30),
            max_component_bytes: 64 << 20,
            fresh_store_per_call: false,
        }
    }
}
