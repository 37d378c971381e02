//! The SO-101 arm as hymes describes it.
//!
//! Five revolute joints (shoulder_pan, shoulder_lift, elbow_flex, wrist_flex, wrist_roll) and a
//! jaw gripper, each turning about its local z axis. The numbers are the public SO-101 description's
//! ("new calibration": every joint's zero is the middle of its range), written down here as our own
//! constants ([`description`]). On top of them:
//!
//! - [`tcp_pose`] / [`tcp_position`]: forward kinematics of the tool centre point (`gripper_frame`);
//! - [`tcp_jacobian`]: the 3x5 positional Jacobian, from the joint axes (z_i x (p_tcp - p_i));
//! - [`tcp_kinematics`] / [`tcp_positions`]: the same for many configurations at once, in one
//!   vectorised pass of the chain; [`tcp_kinematics_f32`] / [`tcp_kinematics_packed`] in single
//!   precision, twice the rows an instruction (what guided sampling calls for every chunk row and
//!   step);
//! - [`ik`]: damped-least-squares inverse kinematics, optionally holding an approach direction;
//! - [`limits`]: joint limits, the gripper's jaw range mapped to an opening in 0..1 (0 closed,
//!   1 open, as the WIT interface has it) and the per-step velocity limit of position control.
//!
//! Units: metres and radians in the robot base frame (x forward, y left, z up).
//!
//! | item | unit |
//! |---|---|
//! | joint positions, `*_rad` | rad |
//! | positions, `*_m` | m |
//! | gripper opening | 0..1, 0 closed |
//! | velocity limit | rad per control step |

mod batch;
pub mod description;
mod ik;
mod kinematics;
pub mod limits;

pub use batch::{
    JacobianColumns, PACKED_ROWS, PackedColumn, tcp_kinematics, tcp_kinematics_f32,
    tcp_kinematics_packed, tcp_positions,
};
pub use description::{ARM_JOINTS, JOINT_NAMES};
pub use ik::{Approach, IkOptions, IkSolution, ik};
pub use kinematics::{frame_positions, tcp_approach, tcp_jacobian, tcp_pose, tcp_position};
pub use limits::{
    GRIPPER_JAW_LIMITS_RAD, HOME_RAD, JOINT_LIMITS_RAD, MAX_ACTION_STEP_RAD, MAX_GRIPPER_STEP_RAD,
    MAX_STEP_RAD, clamp_joints, gripper_opening, jaw_rad_from_opening, limit_step,
};

/// Joint positions of the five arm joints, radians, in [`JOINT_NAMES`] order.
pub type Joints = [f64; ARM_JOINTS];

/// A position-control action: the five arm joints then the gripper jaw, radians.
pub type Action = [f64; ARM_JOINTS + 1];
