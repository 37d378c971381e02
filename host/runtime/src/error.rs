//! What can go wrong with a program, as one enum a caller can match.

use std::time::Duration;

/// A failure of a program: loading it, calling it, or what it returned.
///
/// Every variant names the bound or the field involved, so one line (its `Display`) tells a user
/// what is wrong. After any call error the program stays usable: the next call gets a fresh store.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProgramError {
    /// The bytes are not a WebAssembly component (random bytes, a truncated file, a core module).
    #[error("malformed component: {reason}")]
    Malformed { reason: String },
    /// The component implements another version of the interface than any this host supports.
    #[error("interface mismatch: the program implements {found}, this host supports {supported}")]
    InterfaceMismatch { found: String, supported: String },
    /// The component imports something the sandbox does not grant (files, sockets, clocks...).
    #[error("forbidden import: the program imports {}, which hymes does not grant", quoted(.imports))]
    ForbiddenImport { imports: Vec<String> },
    /// The component could not be compiled or linked within its bounds.
    #[error("cannot compile the program: {reason}")]
    Compile { reason: String },
    /// The call used up its deterministic instruction budget (which host-side work it asked for
    /// is charged to, see [`crate::Limits::fuel`]).
    #[error("out of fuel: `{function}` used more than its budget of {budget} fuel")]
    OutOfFuel { function: &'static str, budget: u64 },
    /// The episode used up its instruction budget ([`crate::Limits::episode_fuel`]): this call
    /// would have gone past it. The episode ends; a new one (a new instance) starts afresh.
    #[error("episode fuel: `{function}` took the episode past its budget of {budget} fuel")]
    EpisodeFuel { function: &'static str, budget: u64 },
    /// The episode's calls together ran past [`crate::Limits::episode_deadline`].
    #[error("episode deadline: `{function}` took the episode's calls past {limit:?} in all")]
    EpisodeDeadline {
        function: &'static str,
        limit: Duration,
    },
    /// The call ran past its wall-clock deadline.
    #[error("deadline: `{function}` ran longer than {limit:?}")]
    Deadline {
        function: &'static str,
        limit: Duration,
    },
    /// The program asked for more linear memory than allowed.
    #[error("memory limit: `{function}` tried to grow memory past {limit_bytes} bytes")]
    MemoryLimit {
        function: &'static str,
        limit_bytes: usize,
    },
    /// The call recursed past the stack bound.
    #[error("stack overflow: `{function}` exceeded the {limit_bytes}-byte stack")]
    StackOverflow {
        function: &'static str,
        limit_bytes: usize,
    },
    /// The program panicked (Rust `panic!`, `unreachable` instruction), with its message if logged
    /// (cut and escaped as an error string is).
    #[error("guest panic in `{function}`: {message}")]
    Panic {
        function: &'static str,
        message: String,
    },
    /// Any other trap (out-of-bounds access, division by zero, ...).
    #[error("trap in `{function}`: {message}")]
    Trap {
        function: &'static str,
        message: String,
    },
    /// The program returned an error value: it declined, with its reason (cut to
    /// [`crate::Limits::max_error_bytes`], control characters escaped).
    #[error("`{function}` returned an error: {message}")]
    Refused {
        function: &'static str,
        message: String,
    },
    /// The program returned something the host will not use.
    #[error("invalid output from `{function}`: {field}: {reason}")]
    InvalidOutput {
        function: &'static str,
        field: String,
        reason: String,
    },
    /// The program does not export an optional function the host was asked to call.
    #[error("the program does not export `{function}`")]
    Missing { function: &'static str },
    /// A call that needs the memory came before `init` (or `set_memory`) gave the program one.
    #[error("`{function}` needs a memory: call `init` (or `set_memory`) first")]
    NoMemory { function: &'static str },
}

impl ProgramError {
    /// Whether this error used up a budget of the whole episode: the episode must end.
    pub fn ends_episode(&self) -> bool {
        matches!(
            self,
            ProgramError::EpisodeFuel { .. } | ProgramError::EpisodeDeadline { .. }
        )
    }

    /// A short machine-readable kind, stable across versions (for reports and JUnit).
    pub fn kind(&self) -> &'static str {
        match self {
            ProgramError::Malformed { .. } => "malformed",
            ProgramError::InterfaceMismatch { .. } => "interface-mismatch",
            ProgramError::ForbiddenImport { .. } => "forbidden-import",
            ProgramError::Compile { .. } => "compile",
            ProgramError::OutOfFuel { .. } => "out-of-fuel",
            ProgramError::Deadline { .. } => "deadline",
            ProgramError::EpisodeFuel { .. } => "episode-fuel",
            ProgramError::EpisodeDeadline { .. } => "episode-deadline",
            ProgramError::MemoryLimit { .. } => "memory-limit",
            ProgramError::StackOverflow { .. } => "stack-overflow",
            ProgramError::Panic { .. } => "panic",
            ProgramError::Trap { .. } => "trap",
            ProgramError::Refused { .. } => "refused",
            ProgramError::InvalidOutput { .. } => "invalid-output",
            ProgramError::Missing { .. } => "missing",
            ProgramError::NoMemory { .. } => "no-memory",
        }
    }
}

fn quoted(names: &[String]) -> String {
    names
        .iter()
        .map(|n| format!("`{n}`"))
        .collect::<Vec<_>>()
        .join(", ")
}
