//! # hymes-robot: the real SO-101
//!
//! What it takes to run the HyMeS loop on a real SO-101 arm instead of the arena:
//!
//! | module | what it is |
//! |---|---|
//! | [`calibration`] | LeRobot's calibration file (per motor: id, drive mode, homing offset, range), ticks <-> the host's radians and gripper opening |
//! | `calibrate` | making one: [`Calibrator`]'s steps (middle pose, then every joint through its range) |
//! | `arm` | [`So101`]: six STS3215 servos on a hymes-feetech [`Bus`](hymes_feetech::Bus), read and commanded in radians |
//! | `guard` | [`Guard`]: each target within reach of the measured position (LeRobot's `max_relative_target`) |
//! | `keypoints` | [`KeypointSource`]: what the cameras show, from a user's detector ([`SocketKeypoints`]: JSON lines on a Unix socket) |
//! | `environment` | [`RobotEnvironment`] and [`RobotSimulator`] behind hymes-env's seams: a fixed control rate, faults that hold the arm and end the episode typed, a [`Watchdog`], a stop flag for Ctrl-C; [`NoGroundTruth`], the scorer of a world nobody scores |
//!
//! Nothing here reaches a program but what the robot senses (EVALUATION.md rule 1): its joints,
//! the end effector computed from them, the gripper, and the keypoints a detector reports.

mod arm;
mod calibrate;
pub mod calibration;
mod environment;
mod guard;
mod keypoints;

pub use arm::{ArmError, MOTORS, MotorState, So101};
pub use calibrate::{Calibrator, FinishError};
pub use calibration::{Calibration, CalibrationError, MOTOR_NAMES, MotorCalibration};
pub use environment::{
    NoGroundTruth, PolicyInput, RobotConfig, RobotEnvironment, RobotSimulator, RobotStats,
    SharedArm, Watchdog, lock,
};
pub use guard::{Guard, Guarded};
pub use keypoints::{KeypointSource, NoKeypoints, SocketKeypoints, parse_line};
