//! What can go wrong on the bus, typed.

use crate::packet::Instruction;

/// A byte string that is not a well-formed packet.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    #[error("a packet of {len} bytes is shorter than the 6 of an empty status packet")]
    Short { len: usize },
    #[error("the packet does not start with the FF FF header")]
    NoHeader,
    #[error("LEN {len} does not fit the packet")]
    BadLength { len: u8 },
    #[error("checksum {got:#04x}, expected {expected:#04x}")]
    Checksum { expected: u8, got: u8 },
    #[error("{params} parameter bytes do not fit one packet (253 at most)")]
    TooLong { params: usize },
}

/// The error bits of a status packet, named as the STS manual names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServoStatus(pub u8);

impl ServoStatus {
    const BITS: [(u8, &'static str); 8] = [
        (0x01, "input voltage"),
        (0x02, "angle limit"),
        (0x04, "overheating"),
        (0x08, "range"),
        (0x10, "overcurrent"),
        (0x20, "checksum"),
        (0x40, "overload"),
        (0x80, "instruction"),
    ];

    /// The names of the bits set.
    pub fn names(self) -> Vec<&'static str> {
        Self::BITS
            .iter()
            .filter(|(bit, _)| self.0 & bit != 0)
            .map(|(_, name)| *name)
            .collect()
    }
}

impl std::fmt::Display for ServoStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:#04x} ({})", self.0, self.names().join(", "))
    }
}

/// A bus transaction that failed. Transient kinds ([`BusError::is_transient`]) are retried by
/// [`Bus`](crate::Bus) before they are returned, wrapped in [`BusError::GaveUp`].
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("cannot open the serial port {port}: {message}")]
    Open { port: String, message: String },
    #[error("serial port I/O: {0}")]
    Io(#[from] std::io::Error),
    #[error("servo {id}: no answer to {instruction} within {timeout_ms} ms ({got} bytes came)")]
    Timeout {
        id: u8,
        instruction: Instruction,
        timeout_ms: u64,
        got: usize,
    },
    #[error("servo {id}: a damaged answer to {instruction}: {error}")]
    Packet {
        id: u8,
        instruction: Instruction,
        error: PacketError,
    },
    #[error("servo {expected}: the answer to {instruction} came from id {got}")]
    WrongId {
        expected: u8,
        got: u8,
        instruction: Instruction,
    },
    #[error("servo {id}: {instruction} answered {got} bytes, expected {expected}")]
    ShortRead {
        id: u8,
        instruction: Instruction,
        expected: usize,
        got: usize,
    },
    #[error("servo {id} reports an error: {status}")]
    Servo { id: u8, status: ServoStatus },
    #[error("{value} does not fit register {register} (servo {id})")]
    Value {
        id: u8,
        register: &'static str,
        value: i32,
    },
    #[error("{0}")]
    Request(PacketError),
    #[error("gave up after {attempts} attempts: {last}")]
    GaveUp { attempts: u32, last: Box<BusError> },
}

impl BusError {
    /// A fault the next attempt may not see: a lost or damaged answer, one from the wrong servo.
    pub fn is_transient(&self) -> bool {
        matches!(
            self,
            BusError::Timeout { .. }
                | BusError::Packet { .. }
                | BusError::WrongId { .. }
                | BusError::ShortRead { .. }
        )
    }

    /// The error behind the retries.
    pub fn root(&self) -> &BusError {
        match self {
            BusError::GaveUp { last, .. } => last.root(),
            e => e,
        }
    }
}
