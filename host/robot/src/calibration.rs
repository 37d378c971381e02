//! LeRobot's SO-101 calibration file, and raw ticks <-> the host's joint radians.
//!
//! SO-101 owners calibrate with LeRobot (`lerobot-calibrate`), which writes one JSON object per
//! arm, keyed by motor name:
//!
//! ```json
//! { "shoulder_pan": { "id": 1, "drive_mode": 0, "homing_offset": -1365, "range_min": 746, "range_max": 3477 }, ... }
//! ```
//!
//! `homing_offset` is what the servo's Homing_Offset register holds (Present_Position = encoder -
//! offset, so the middle of a joint's travel reads about 2047); `range_min`/`range_max` are the
//! extremes of Present_Position seen while the joint was moved through its range (also written to
//! the servo's position limits); `drive_mode` 1 turns a joint's direction round.
//!
//! hymes's joint convention is the SO-101 description's: radians, zero in the middle of each
//! joint's range ("new calibration"), so an arm joint is `(ticks - middle) * 2 pi / 4096`
//! (negated for drive mode 1), clamped into its range on the way back. The gripper is its
//! opening 0..1 over its range (`range_min` closed), and the jaw angle the action space uses is
//! that opening on the jaw's range (hymes-so101's `jaw_rad_from_opening`).

use std::path::Path;

use hymes_so101::{ARM_JOINTS, Action, gripper_opening, jaw_rad_from_opening};
use serde::{Deserialize, Serialize};

/// The motors in action order, as LeRobot names them (ids 1..6).
pub const MOTOR_NAMES: [&str; ARM_JOINTS + 1] = [
    "shoulder_pan",
    "shoulder_lift",
    "elbow_flex",
    "wrist_flex",
    "wrist_roll",
    "gripper",
];

/// Ticks in one turn of an STS3215's encoder.
const TICKS: f64 = 4096.0;

/// One motor's calibration, as LeRobot writes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct MotorCalibration {
    pub id: u8,
    pub drive_mode: u8,
    pub homing_offset: i32,
    pub range_min: i32,
    pub range_max: i32,
}

/// A calibration file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("cannot read the calibration {path}: {message}")]
    Read { path: String, message: String },
    #[error(
        "the calibration is not LeRobot's JSON (motor name -> id, drive_mode, homing_offset, range_min, range_max): {0}"
    )]
    Json(String),
    #[error(
        "the calibration has no motor {0:?} (an SO-101 has shoulder_pan, shoulder_lift, elbow_flex, wrist_flex, wrist_roll, gripper)"
    )]
    Missing(&'static str),
    #[error("the calibration names a motor {0:?} that an SO-101 does not have")]
    Unknown(String),
    #[error("motor {motor}: range_min {min} and range_max {max} are not a range within 0..=4095")]
    Range {
        motor: &'static str,
        min: i32,
        max: i32,
    },
    #[error("motor {motor}: drive_mode {drive_mode} is neither 0 nor 1")]
    DriveMode { motor: &'static str, drive_mode: u8 },
    #[error(
        "motor {motor}: homing_offset {offset} is outside -2047..=2047 (the register's 11 bits)"
    )]
    HomingOffset { motor: &'static str, offset: i32 },
    #[error("motors {first} and {second} have the same id {id}")]
    DuplicateId {
        first: &'static str,
        second: &'static str,
        id: u8,
    },
    #[error("motor {motor}: id {id} is not a servo id (1..=252)")]
    Id { motor: &'static str, id: u8 },
}

/// The six motors' calibrations, in action order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Calibration {
    pub motors: [MotorCalibration; ARM_JOINTS + 1],
}

impl Calibration {
    /// Reads and checks a LeRobot calibration file.
    pub fn load(path: &Path) -> Result<Calibration, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|e| CalibrationError::Read {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Calibration::from_json(&text)
    }

    /// Parses and checks LeRobot's JSON.
    pub fn from_json(text: &str) -> Result<Calibration, CalibrationError> {
        let map: std::collections::BTreeMap<String, MotorCalibration> =
            serde_json::from_str(text).map_err(|e| CalibrationError::Json(e.to_string()))?;
        if let Some(unknown) = map.keys().find(|k| !MOTOR_NAMES.contains(&k.as_str())) {
            return Err(CalibrationError::Unknown(unknown.clone()));
        }
        let mut motors = [MotorCalibration {
            id: 0,
            drive_mode: 0,
            homing_offset: 0,
            range_min: 0,
            range_max: 0,
        }; ARM_JOINTS + 1];
        for (slot, name) in motors.iter_mut().zip(MOTOR_NAMES) {
            *slot = *map.get(name).ok_or(CalibrationError::Missing(name))?;
        }
        let calibration = Calibration { motors };
        calibration.check()?;
        Ok(calibration)
    }

    /// Every motor's values are usable and the ids distinct.
    pub fn check(&self) -> Result<(), CalibrationError> {
        for (i, (m, motor)) in self.motors.iter().zip(MOTOR_NAMES).enumerate() {
            if !(1..=252).contains(&m.id) {
                return Err(CalibrationError::Id { motor, id: m.id });
            }
            if m.drive_mode > 1 {
                return Err(CalibrationError::DriveMode {
                    motor,
                    drive_mode: m.drive_mode,
                });
            }
            if !(-2047..=2047).contains(&m.homing_offset) {
                return Err(CalibrationError::HomingOffset {
                    motor,
                    offset: m.homing_offset,
                });
            }
            if !(0 <= m.range_min && m.range_min < m.range_max && m.range_max <= 4095) {
                return Err(CalibrationError::Range {
                    motor,
                    min: m.range_min,
                    max: m.range_max,
                });
            }
            if let Some(j) = self.motors[..i].iter().position(|o| o.id == m.id) {
                return Err(CalibrationError::DuplicateId {
                    first: MOTOR_NAMES[j],
                    second: motor,
                    id: m.id,
                });
            }
        }
        Ok(())
    }

    /// LeRobot's JSON (motors in action order, pretty-printed as LeRobot writes it).
    pub fn to_json(&self) -> String {
        let mut out = serde_json::Map::new();
        for (m, name) in self.motors.iter().zip(MOTOR_NAMES) {
            out.insert(
                name.to_string(),
                serde_json::to_value(m).unwrap_or(serde_json::Value::Null),
            );
        }
        serde_json::to_string_pretty(&serde_json::Value::Object(out)).unwrap_or_default() + "\n"
    }

    /// The servo ids in action order.
    pub fn ids(&self) -> [u8; ARM_JOINTS + 1] {
        self.motors.map(|m| m.id)
    }

    /// Present positions (ticks) as an action: five joint angles then the jaw angle, radians.
    pub fn to_action(&self, ticks: &[i32; ARM_JOINTS + 1]) -> Action {
        let mut out = [0.0; ARM_JOINTS + 1];
        for (i, (m, t)) in self.motors.iter().zip(ticks).enumerate() {
            out[i] = if i < ARM_JOINTS {
                joint_rad(m, *t)
            } else {
                jaw_rad_from_opening(gripper_from_ticks(m, *t))
            };
        }
        out
    }

    /// An action (radians) as goal positions (ticks), each clamped into its motor's range.
    /// Non-finite entries are None (the caller holds that motor).
    pub fn to_ticks(&self, action: &Action) -> [Option<i32>; ARM_JOINTS + 1] {
        let mut out = [None; ARM_JOINTS + 1];
        for (i, (m, v)) in self.motors.iter().zip(action).enumerate() {
            if !v.is_finite() {
                continue;
            }
            out[i] = Some(if i < ARM_JOINTS {
                joint_ticks(m, *v)
            } else {
                gripper_ticks(m, gripper_opening(*v))
            });
        }
        out
    }
}

fn sign(m: &MotorCalibration) -> f64 {
    if m.drive_mode == 1 { -1.0 } else { 1.0 }
}

fn middle(m: &MotorCalibration) -> f64 {
    0.5 * f64::from(m.range_min + m.range_max)
}

/// An arm joint's angle for a present position, radians (zero mid-range).
pub fn joint_rad(m: &MotorCalibration, ticks: i32) -> f64 {
    sign(m) * (f64::from(ticks) - middle(m)) * std::f64::consts::TAU / TICKS
}

/// The goal position for an arm joint's angle, clamped into the joint's range.
pub fn joint_ticks(m: &MotorCalibration, rad: f64) -> i32 {
    let t = middle(m) + sign(m) * rad * TICKS / std::f64::consts::TAU;
    (t.round() as i32).clamp(m.range_min, m.range_max)
}

/// The gripper's opening 0..1 for a present position (range_min closed, or range_max in drive
/// mode 1).
pub fn gripper_from_ticks(m: &MotorCalibration, ticks: i32) -> f64 {
    let u = (f64::from(ticks - m.range_min) / f64::from(m.range_max - m.range_min)).clamp(0.0, 1.0);
    if m.drive_mode == 1 { 1.0 - u } else { u }
}

/// The goal position for a gripper opening 0..1.
pub fn gripper_ticks(m: &MotorCalibration, opening: f64) -> i32 {
    let u = opening.clamp(0.0, 1.0);
    let u = if m.drive_mode == 1 { 1.0 - u } else { u };
    let t = f64::from(m.range_min) + u * f64::from(m.range_max - m.range_min);
    (t.round() as i32).clamp(m.range_min, m.range_max)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A follower arm's file as LeRobot writes it (numbers of a typical SO-101).
    pub(crate) const LEROBOT_FILE: &str = r#"{
        "shoulder_pan": {"id": 1, "drive_mode": 0, "homing_offset": -1365, "range_min": 746, "range_max": 3477},
        "shoulder_lift": {"id": 2, "drive_mode": 0, "homing_offset": -1200, "range_min": 822, "range_max": 3211},
        "elbow_flex": {"id": 3, "drive_mode": 0, "homing_offset": -986, "range_min": 901, "range_max": 3110},
        "wrist_flex": {"id": 4, "drive_mode": 0, "homing_offset": -1696, "range_min": 849, "range_max": 3216},
        "wrist_roll": {"id": 5, "drive_mode": 0, "homing_offset": 1213, "range_min": 0, "range_max": 4095},
        "gripper": {"id": 6, "drive_mode": 0, "homing_offset": 1424, "range_min": 2033, "range_max": 3480}
    }"#;

    #[test]
    fn lerobots_file_reads_and_writes_back_the_same() {
        let c = Calibration::from_json(LEROBOT_FILE).unwrap();
        assert_eq!(c.ids(), [1, 2, 3, 4, 5, 6]);
        assert_eq!(c.motors[0].homing_offset, -1365);
        assert_eq!(Calibration::from_json(&c.to_json()).unwrap(), c);
    }

    #[test]
    fn the_middle_of_a_range_is_zero_and_ticks_round_trip_within_one() {
        let c = Calibration::from_json(LEROBOT_FILE).unwrap();
        let mid: [i32; 6] = c.motors.map(|m| (m.range_min + m.range_max) / 2);
        let a = c.to_action(&mid);
        for v in &a[..5] {
            assert!(v.abs() < 0.002, "{a:?}");
        }
        for ticks in [
            [1000, 1000, 1000, 1000, 100, 2100],
            [3400, 3000, 3100, 3200, 4000, 3400],
        ] {
            let back = c.to_ticks(&c.to_action(&ticks));
            for (t, b) in ticks.iter().zip(back) {
                assert!((t - b.unwrap()).abs() <= 1, "{ticks:?} -> {back:?}");
            }
        }
        // 1024 ticks from the middle is a quarter turn.
        let quarter = joint_rad(&c.motors[1], (822 + 3211) / 2 + 1024);
        assert!((quarter - std::f64::consts::FRAC_PI_2).abs() < 0.002);
        // Past the range the goal is clamped into it; NaN holds.
        let far = c.to_ticks(&[10.0, -10.0, f64::NAN, 0.0, 0.0, 9.0]);
        assert_eq!(far[0], Some(3477));
        assert_eq!(far[1], Some(822));
        assert_eq!(far[2], None);
        assert_eq!(far[5], Some(3480), "the jaw clamped to open");
    }

    #[test]
    fn drive_mode_one_turns_the_direction_round() {
        let mut m = Calibration::from_json(LEROBOT_FILE).unwrap().motors[0];
        let plus = joint_rad(&m, 2500);
        m.drive_mode = 1;
        assert!((joint_rad(&m, 2500) + plus).abs() < 1e-12);
        assert_eq!(joint_ticks(&m, joint_rad(&m, 2500)), 2500);
        let mut g = Calibration::from_json(LEROBOT_FILE).unwrap().motors[5];
        assert_eq!(gripper_from_ticks(&g, g.range_min), 0.0);
        g.drive_mode = 1;
        assert_eq!(gripper_from_ticks(&g, g.range_min), 1.0);
        assert_eq!(gripper_ticks(&g, 1.0), g.range_min);
    }

    #[test]
    fn bad_calibration_files_are_refused_naming_what_is_wrong() {
        let cases: [(String, &str); 9] = [
            ("not json".into(), "not LeRobot's JSON"),
            ("[1, 2]".into(), "not LeRobot's JSON"),
            (LEROBOT_FILE.replace("\"id\": 6,", ""), "missing field `id`"),
            (
                LEROBOT_FILE.replace("\"gripper\"", "\"jaw\""),
                "motor \"jaw\" that an SO-101 does not have",
            ),
            (
                LEROBOT_FILE.replace("\"range_min\": 746", "\"range_min\": 3500"),
                "shoulder_pan: range_min 3500 and range_max 3477",
            ),
            (
                LEROBOT_FILE.replace("\"range_max\": 3110", "\"range_max\": 5000"),
                "elbow_flex: range_min 901 and range_max 5000",
            ),
            (
                LEROBOT_FILE.replace("\"id\": 3,", "\"id\": 2,"),
                "shoulder_lift and elbow_flex have the same id 2",
            ),
            (
                LEROBOT_FILE.replace(
                    "\"drive_mode\": 0, \"homing_offset\": -986",
                    "\"drive_mode\": 2, \"homing_offset\": -986",
                ),
                "drive_mode 2",
            ),
            (
                LEROBOT_FILE.replace("-1696", "-3000"),
                "homing_offset -3000",
            ),
        ];
        for (text, expected) in cases {
            let e = Calibration::from_json(&text).unwrap_err().to_string();
            assert!(e.contains(expected), "{expected:?} not in {e:?}");
        }
        let only_five = r#"{"shoulder_pan": {"id": 1, "drive_mode": 0, "homing_offset": 0, "range_min": 0, "range_max": 10}}"#;
        assert!(matches!(
            Calibration::from_json(only_five),
            Err(CalibrationError::Missing("shoulder_lift"))
        ));
        let e = Calibration::load(Path::new("no/such/file.json")).unwrap_err();
        assert!(e.to_string().contains("no/such/file.json"), "{e}");
    }
}
