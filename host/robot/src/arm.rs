//! The SO-101 on its bus: six STS3215 servos read and commanded in radians through a
//! calibration.

use hymes_feetech::control_table::{
    GOAL_POSITION, HOMING_OFFSET, LOCK, MAX_POSITION_LIMIT, MIN_POSITION_LIMIT, MODEL_NUMBER,
    PRESENT_LOAD, PRESENT_POSITION, PRESENT_TEMPERATURE, PRESENT_VOLTAGE, STS3215_MODEL,
    TORQUE_ENABLE,
};
use hymes_feetech::{Bus, BusError, Register};
use hymes_so101::{ARM_JOINTS, Action};

use crate::calibration::{Calibration, MOTOR_NAMES};

/// Motors on the arm.
pub const MOTORS: usize = ARM_JOINTS + 1;

/// What stops the arm from being used.
#[derive(Debug, thiserror::Error)]
pub enum ArmError {
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    #[error("{motor} (id {id}) is not an STS3215: model number {model}, expected 777")]
    Model {
        motor: &'static str,
        id: u8,
        model: i32,
    },
    #[error(
        "{motor} (id {id}): the servo's {register} is {servo}, the calibration file says {file}; \
         pass --write-calibration to write the file's values to the servos (torque off), or \
         calibrate again"
    )]
    Mismatch {
        motor: &'static str,
        id: u8,
        register: &'static str,
        servo: i32,
        file: i32,
    },
}

/// One motor's state, for `hymes robot status`.
#[derive(Debug, Clone, PartialEq)]
pub struct MotorState {
    pub name: &'static str,
    pub id: u8,
    pub ticks: i32,
    /// Joint angle (arm joints) or jaw angle (gripper), radians.
    pub rad: f64,
    pub voltage_v: f64,
    pub temperature_c: i32,
    /// Load, percent of stall torque (sign: direction).
    pub load_percent: f64,
    pub torque_on: bool,
}

/// The calibration registers a servo must hold for a file to apply.
const CALIBRATION_REGISTERS: [Register; 3] =
    [HOMING_OFFSET, MIN_POSITION_LIMIT, MAX_POSITION_LIMIT];

fn file_value(register: Register, m: &crate::MotorCalibration) -> i32 {
    match register.address {
        a if a == HOMING_OFFSET.address => m.homing_offset,
        a if a == MIN_POSITION_LIMIT.address => m.range_min,
        _ => m.range_max,
    }
}

/// The arm: its bus and calibration, and the last present positions read.
#[derive(Debug)]
pub struct So101 {
    bus: Bus,
    calibration: Calibration,
    ids: [u8; MOTORS],
    last_ticks: Option<[i32; MOTORS]>,
}

impl So101 {
    /// Connects: every servo answers and is an STS3215, and holds the calibration's homing
    /// offset and position limits (written to them, torque off, when `write_calibration`; a
    /// mismatch is an error otherwise, as LeRobot asks before it writes).
    pub fn connect(
        mut bus: Bus,
        calibration: Calibration,
        write_calibration: bool,
    ) -> Result<So101, ArmError> {
        let ids = calibration.ids();
        for (id, motor) in ids.iter().zip(MOTOR_NAMES) {
            let model = bus.read(*id, MODEL_NUMBER)?;
            if model != i32::from(STS3215_MODEL) {
                return Err(ArmError::Model {
                    motor,
                    id: *id,
                    model,
                });
            }
        }
        let mut arm = So101 {
            bus,
            calibration,
            ids,
            last_ticks: None,
        };
        let mismatches = arm.calibration_mismatches()?;
        if let Some(first) = mismatches.into_iter().next() {
            if !write_calibration {
                return Err(first);
            }
            arm.write_calibration()?;
        }
        arm.read_ticks()?;
        Ok(arm)
    }

    /// Each servo register that differs from the calibration file.
    fn calibration_mismatches(&mut self) -> Result<Vec<ArmError>, ArmError> {
        let mut out = Vec::new();
        for (m, motor) in self.calibration.motors.iter().zip(MOTOR_NAMES) {
            for register in CALIBRATION_REGISTERS {
                let servo = self.bus.read(m.id, register)?;
                let file = file_value(register, m);
                if servo != file {
                    out.push(ArmError::Mismatch {
                        motor,
                        id: m.id,
                        register: register.name,
                        servo,
                        file,
                    });
                }
            }
        }
        Ok(out)
    }

    /// Writes the calibration's homing offsets and position limits to the servos' EEPROM, torque
    /// off (the arm goes limp).
    pub fn write_calibration(&mut self) -> Result<(), ArmError> {
        self.torque(false)?;
        for m in self.calibration.motors {
            self.bus.write(m.id, LOCK, 0)?;
            for register in CALIBRATION_REGISTERS {
                self.bus.write(m.id, register, file_value(register, &m))?;
            }
            self.bus.write(m.id, LOCK, 1)?;
        }
        Ok(())
    }

    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// The bus, for calibration and diagnostics.
    pub fn bus(&mut self) -> &mut Bus {
        &mut self.bus
    }

    /// Present positions, ticks, in action order (one sync read).
    pub fn read_ticks(&mut self) -> Result<[i32; MOTORS], ArmError> {
        let values = self.bus.sync_read(&self.ids, PRESENT_POSITION)?;
        let mut ticks = [0; MOTORS];
        for (t, v) in ticks.iter_mut().zip(values) {
            *t = v;
        }
        self.last_ticks = Some(ticks);
        Ok(ticks)
    }

    /// Where the arm is: five joint angles then the jaw angle, radians.
    pub fn read_action(&mut self) -> Result<Action, ArmError> {
        let ticks = self.read_ticks()?;
        Ok(self.calibration.to_action(&ticks))
    }

    /// The present positions last read, if any.
    pub fn last_ticks(&self) -> Option<[i32; MOTORS]> {
        self.last_ticks
    }

    /// Goal positions for an action (radians), one sync write; a non-finite entry holds its
    /// motor at its last present position. A goal turns an STS3215's torque on.
    pub fn command(&mut self, action: &Action) -> Result<(), ArmError> {
        let goals = self.calibration.to_ticks(action);
        let held = self.last_ticks;
        let values: Vec<(u8, i32)> = self
            .ids
            .iter()
            .zip(goals)
            .enumerate()
            .filter_map(|(i, (id, g))| g.or(held.map(|h| h[i])).map(|g| (*id, g)))
            .collect();
        self.bus.sync_write(GOAL_POSITION, &values)?;
        Ok(())
    }

    /// Goal = the last present positions read (no answer needed: works on a bus that has gone
    /// quiet, as long as it still carries what is sent).
    pub fn hold_last(&mut self) -> Result<(), ArmError> {
        if let Some(ticks) = self.last_ticks {
            let values: Vec<(u8, i32)> = self.ids.iter().copied().zip(ticks).collect();
            self.bus.sync_write(GOAL_POSITION, &values)?;
        }
        Ok(())
    }

    /// Reads where the arm is and makes that its goal: it stops where it is, torque on.
    pub fn hold(&mut self) -> Result<(), ArmError> {
        self.read_ticks()?;
        self.hold_last()
    }

    /// Torque on (holds its goal) or off (limp) on every motor, one sync write.
    pub fn torque(&mut self, on: bool) -> Result<(), ArmError> {
        let values: Vec<(u8, i32)> = self.ids.iter().map(|id| (*id, i32::from(on))).collect();
        self.bus.sync_write(TORQUE_ENABLE, &values)?;
        Ok(())
    }

    /// Every motor's position, voltage, temperature, load and torque state.
    pub fn status(&mut self) -> Result<Vec<MotorState>, ArmError> {
        let ticks = self.read_ticks()?;
        let rad = self.calibration.to_action(&ticks);
        let mut out = Vec::with_capacity(MOTORS);
        for (i, id) in self.ids.iter().enumerate() {
            out.push(MotorState {
                name: MOTOR_NAMES[i],
                id: *id,
                ticks: ticks[i],
                rad: rad[i],
                voltage_v: f64::from(self.bus.read(*id, PRESENT_VOLTAGE)?) / 10.0,
                temperature_c: self.bus.read(*id, PRESENT_TEMPERATURE)?,
                load_percent: f64::from(self.bus.read(*id, PRESENT_LOAD)?) / 10.0,
                torque_on: self.bus.read(*id, TORQUE_ENABLE)? != 0,
            });
        }
        Ok(out)
    }

    /// Goal positions the servos hold now, ticks (tests and diagnostics).
    pub fn goal_ticks(&mut self) -> Result<Vec<i32>, ArmError> {
        Ok(self.bus.sync_read(&self.ids, GOAL_POSITION)?)
    }
}
