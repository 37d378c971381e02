//! Making a calibration as LeRobot does: the arm limp, posed in the middle of every joint's
//! range (homing offsets so that pose reads 2047), then each joint moved through its whole range
//! while the extremes are recorded. The wrist roll turns all the way round: its range is the
//! whole turn. [`Calibrator`] is the procedure's steps; `hymes robot calibrate` prompts for them.

use hymes_feetech::control_table::{
    HOMING_OFFSET, LOCK, MAX_POSITION_LIMIT, MIN_POSITION_LIMIT, PRESENT_POSITION, TORQUE_ENABLE,
};
use hymes_feetech::{Bus, BusError};

use crate::arm::MOTORS;
use crate::calibration::{Calibration, CalibrationError, MotorCalibration};

/// Half a turn, ticks: where the middle pose reads once the offsets are written.
const HALF_TURN: i32 = 2047;
/// The motor that turns all the way round (action order).
const WRIST_ROLL: usize = 4;

/// A calibration in the making.
#[derive(Debug, Clone)]
pub struct Calibrator {
    ids: [u8; MOTORS],
    offsets: [i32; MOTORS],
    min: [i32; MOTORS],
    max: [i32; MOTORS],
    samples: u32,
}

fn write_eeprom(
    bus: &mut Bus,
    id: u8,
    values: &[(hymes_feetech::Register, i32)],
) -> Result<(), BusError> {
    bus.write(id, LOCK, 0)?;
    for (register, value) in values {
        bus.write(id, *register, *value)?;
    }
    bus.write(id, LOCK, 1)
}

impl Calibrator {
    /// Every motor answers; torque off (the arm goes limp: hold it), offsets 0, limits the
    /// whole turn.
    pub fn begin(bus: &mut Bus, ids: [u8; MOTORS]) -> Result<Calibrator, BusError> {
        for id in ids {
            bus.ping(id)?;
        }
        for id in ids {
            bus.write(id, TORQUE_ENABLE, 0)?;
            write_eeprom(
                bus,
                id,
                &[
                    (HOMING_OFFSET, 0),
                    (MIN_POSITION_LIMIT, 0),
                    (MAX_POSITION_LIMIT, 4095),
                ],
            )?;
        }
        Ok(Calibrator {
            ids,
            offsets: [0; MOTORS],
            min: [i32::MAX; MOTORS],
            max: [i32::MIN; MOTORS],
            samples: 0,
        })
    }

    /// The arm is posed in the middle of its range: each motor's homing offset makes this pose
    /// read half a turn, and is written to the servo.
    pub fn record_middle(&mut self, bus: &mut Bus) -> Result<[i32; MOTORS], BusError> {
        let raw = bus.sync_read(&self.ids, PRESENT_POSITION)?;
        for (i, (id, r)) in self.ids.iter().zip(raw).enumerate() {
            let offset = (r - HALF_TURN).clamp(-2047, 2047);
            write_eeprom(bus, *id, &[(HOMING_OFFSET, offset)])?;
            self.offsets[i] = offset;
        }
        Ok(self.offsets)
    }

    /// One reading while the joints are moved through their ranges; the extremes so far.
    pub fn sample(&mut self, bus: &mut Bus) -> Result<[i32; MOTORS], BusError> {
        let present = bus.sync_read(&self.ids, PRESENT_POSITION)?;
        for (i, p) in present.iter().enumerate() {
            self.min[i] = self.min[i].min(*p);
            self.max[i] = self.max[i].max(*p);
        }
        self.samples += 1;
        let mut out = [0; MOTORS];
        out.copy_from_slice(&present);
        Ok(out)
    }

    /// The extremes recorded so far, (min, max) per motor.
    pub fn ranges(&self) -> [(i32, i32); MOTORS] {
        std::array::from_fn(|i| (self.min[i], self.max[i]))
    }

    /// The calibration (drive mode 0 for every motor, as LeRobot's SO-101 has it), checked, and
    /// its ranges written to the servos' position limits (as LeRobot does). A joint that was not
    /// moved has no range: an error naming it, and nothing written.
    pub fn finish(&self, bus: &mut Bus) -> Result<Calibration, FinishError> {
        let motors = std::array::from_fn(|i| MotorCalibration {
            id: self.ids[i],
            drive_mode: 0,
            homing_offset: self.offsets[i],
            range_min: if i == WRIST_ROLL { 0 } else { self.min[i] },
            range_max: if i == WRIST_ROLL { 4095 } else { self.max[i] },
        });
        let calibration = Calibration { motors };
        calibration.check()?;
        for m in calibration.motors {
            write_eeprom(
                bus,
                m.id,
                &[
                    (MIN_POSITION_LIMIT, m.range_min),
                    (MAX_POSITION_LIMIT, m.range_max),
                ],
            )?;
        }
        Ok(calibration)
    }
}

/// Why a calibration could not be finished.
#[derive(Debug, thiserror::Error)]
pub enum FinishError {
    #[error("{0} (move every joint through its whole range)")]
    Calibration(#[from] CalibrationError),
    #[error("bus: {0}")]
    Bus(#[from] BusError),
}
