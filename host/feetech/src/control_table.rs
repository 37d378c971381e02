//! The STS3215 control-table registers hymes uses.
//!
//! Addresses below 40 are EEPROM (kept over power cycles, written only while [`LOCK`] is 0);
//! from 40 on they are SRAM. One tick is a 4096th of a turn (0.088 degrees).
//!
//! | register | address | bytes | unit | sign bit | access |
//! |---|---|---|---|---|---|
//! | [`MODEL_NUMBER`] | 3 | 2 | - (777 = STS3215) | - | read |
//! | [`ID`] | 5 | 1 | - | - | EEPROM |
//! | [`MIN_POSITION_LIMIT`] | 9 | 2 | ticks | - | EEPROM |
//! | [`MAX_POSITION_LIMIT`] | 11 | 2 | ticks | - | EEPROM |
//! | [`HOMING_OFFSET`] | 31 | 2 | ticks (present = encoder - offset, mod 4096) | 11 | EEPROM |
//! | [`OPERATING_MODE`] | 33 | 1 | 0 position, 1 wheel, 2 PWM, 3 step | - | EEPROM |
//! | [`TORQUE_ENABLE`] | 40 | 1 | 0 off (limp), 1 on | - | SRAM |
//! | [`ACCELERATION`] | 41 | 1 | 100 ticks/s^2 (0 = none) | - | SRAM |
//! | [`GOAL_POSITION`] | 42 | 2 | ticks | 15 | SRAM |
//! | [`LOCK`] | 55 | 1 | 1 EEPROM locked, 0 writable | - | SRAM |
//! | [`PRESENT_POSITION`] | 56 | 2 | ticks | 15 | read |
//! | [`PRESENT_VELOCITY`] | 58 | 2 | ticks/s | 15 | read |
//! | [`PRESENT_LOAD`] | 60 | 2 | 0.1 % of stall torque | 10 | read |
//! | [`PRESENT_VOLTAGE`] | 62 | 1 | 0.1 V | - | read |
//! | [`PRESENT_TEMPERATURE`] | 63 | 1 | degrees Celsius | - | read |
//! | [`MOVING`] | 66 | 1 | 1 while moving | - | read |

use crate::packet::{from_sign_magnitude, to_sign_magnitude};

/// Ticks in one turn of an STS3215's encoder.
pub const TICKS_PER_TURN: u32 = 4096;

/// The model number an STS3215 reports at [`MODEL_NUMBER`].
pub const STS3215_MODEL: u16 = 777;

/// One register: where it is, how wide, whether its value is signed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Register {
    pub name: &'static str,
    pub address: u8,
    /// 1 or 2 bytes.
    pub size: u8,
    /// The bit that carries the sign of a sign-magnitude value.
    pub sign_bit: Option<u8>,
}

impl Register {
    const fn new(name: &'static str, address: u8, size: u8, sign_bit: Option<u8>) -> Register {
        Register {
            name,
            address,
            size,
            sign_bit,
        }
    }

    /// The register's value from its little-endian bytes (sign-magnitude where it is signed).
    /// None when `bytes` is not `size` long.
    pub fn decode(&self, bytes: &[u8]) -> Option<i32> {
        let raw = match (self.size, bytes) {
            (1, [b]) => u16::from(*b),
            (2, [lo, hi]) => u16::from_le_bytes([*lo, *hi]),
            _ => return None,
        };
        Some(match self.sign_bit {
            Some(bit) => from_sign_magnitude(raw, bit),
            None => i32::from(raw),
        })
    }

    /// The little-endian bytes of `value`, or None when it does not fit the register.
    pub fn encode(&self, value: i32) -> Option<Vec<u8>> {
        let raw: u16 = match self.sign_bit {
            Some(bit) => to_sign_magnitude(value, bit)?,
            None => u16::try_from(value).ok()?,
        };
        match self.size {
            1 => Some(vec![u8::try_from(raw).ok()?]),
            _ => Some(raw.to_le_bytes().to_vec()),
        }
    }
}

pub const MODEL_NUMBER: Register = Register::new("Model_Number", 3, 2, None);
pub const ID: Register = Register::new("ID", 5, 1, None);
pub const MIN_POSITION_LIMIT: Register = Register::new("Min_Position_Limit", 9, 2, None);
pub const MAX_POSITION_LIMIT: Register = Register::new("Max_Position_Limit", 11, 2, None);
pub const HOMING_OFFSET: Register = Register::new("Homing_Offset", 31, 2, Some(11));
pub const OPERATING_MODE: Register = Register::new("Operating_Mode", 33, 1, None);
pub const TORQUE_ENABLE: Register = Register::new("Torque_Enable", 40, 1, None);
pub const ACCELERATION: Register = Register::new("Acceleration", 41, 1, None);
pub const GOAL_POSITION: Register = Register::new("Goal_Position", 42, 2, Some(15));
pub const LOCK: Register = Register::new("Lock", 55, 1, None);
pub const PRESENT_POSITION: Register = Register::new("Present_Position", 56, 2, Some(15));
pub const PRESENT_VELOCITY: Register = Register::new("Present_Velocity", 58, 2, Some(15));
pub const PRESENT_LOAD: Register = Register::new("Present_Load", 60, 2, Some(10));
pub const PRESENT_VOLTAGE: Register = Register::new("Present_Voltage", 62, 1, None);
pub const PRESENT_TEMPERATURE: Register = Register::new("Present_Temperature", 63, 1, None);
pub const MOVING: Register = Register::new("Moving", 66, 1, None);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registers_round_trip_their_values_and_refuse_what_does_not_fit() {
        assert_eq!(GOAL_POSITION.encode(3000), Some(vec![0xB8, 0x0B]));
        assert_eq!(GOAL_POSITION.decode(&[0xB8, 0x0B]), Some(3000));
        assert_eq!(HOMING_OFFSET.encode(-904), Some(vec![0x88, 0x0B]));
        assert_eq!(HOMING_OFFSET.decode(&[0x88, 0x0B]), Some(-904));
        assert_eq!(
            HOMING_OFFSET.encode(2048),
            None,
            "past the 11-bit magnitude"
        );
        assert_eq!(TORQUE_ENABLE.encode(256), None);
        assert_eq!(TORQUE_ENABLE.encode(-1), None);
        assert_eq!(PRESENT_POSITION.decode(&[1]), None, "a short read");
        assert_eq!(PRESENT_POSITION.decode(&[0, 0x80]), Some(0));
        assert_eq!(PRESENT_POSITION.decode(&[5, 0x80]), Some(-5));
    }
}
