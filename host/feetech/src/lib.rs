//! # hymes-feetech: a Feetech STS3215 bus driver
//!
//! The SO-101's six joints are Feetech STS3215 servos on one half-duplex serial bus (1 Mbaud,
//! Feetech protocol 0). The host sends an instruction packet; the addressed servo answers with a
//! status packet (a broadcast or a sync write gets none):
//!
//! ```text
//!  instruction:  FF FF | ID | LEN | INST  | PARAM 1 .. PARAM N | CHK      LEN = N + 2
//!  status:       FF FF | ID | LEN | ERROR | PARAM 1 .. PARAM N | CHK      CHK = !(ID + LEN + .. + PARAM N)
//! ```
//!
//! | instruction | byte | params | answer |
//! |---|---|---|---|
//! | PING | 0x01 | - | an empty status packet |
//! | READ | 0x02 | address, length | `length` bytes |
//! | WRITE | 0x03 | address, bytes.. | an empty status packet |
//! | SYNC READ | 0x82 | address, length, id.. (to 0xFE) | one status packet per id, in order |
//! | SYNC WRITE | 0x83 | address, length, (id, bytes..).. (to 0xFE) | none |
//!
//! Multi-byte values are little-endian. Signed registers are sign-magnitude, the sign in a
//! register's own bit (15 for positions, 11 for the homing offset): see [`control_table`].
//!
//! - [`packet`]: encoding and decoding of packets, checksums, sign-magnitude values; every bad
//!   byte string is a typed [`PacketError`], never a panic;
//! - [`Bus`]: transactions over a [`Transport`] (a serial port, or anything that reads and writes
//!   bytes), each retried on a timeout or a damaged answer ([`BusConfig`]), typed errors
//!   ([`BusError`]) naming the servo, the instruction and what went wrong;
//! - [`control_table`]: the STS3215 registers hymes uses, with their units.
//!
//! Tested against feetech-cli's STS3215 model on a pseudo-terminal (python/feetech-bridge), with
//! the official SDK scservo_sdk talking to the same bus in the same test.

mod bus;
pub mod control_table;
mod error;
pub mod packet;
mod transport;

pub use bus::{Bus, BusConfig};
pub use control_table::Register;
pub use error::{BusError, PacketError, ServoStatus};
pub use packet::{BROADCAST_ID, Instruction, StatusPacket};
pub use transport::{SerialTransport, Transport, open_serial};
