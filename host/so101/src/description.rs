//! The SO-101 kinematic description: one row per joint, parent link to child link.
//!
//! Each joint frame sits at `origin_xyz_m` in its parent link's frame, rotated by `origin_rpy_rad`
//! (URDF order: about fixed X, then Y, then Z, i.e. R = Rz(yaw) Ry(pitch) Rx(roll)), and then turns
//! about its own z axis by the joint position. The tool centre point (`gripper_frame`) is fixed in
//! the gripper link (the link that `wrist_roll` turns); the jaw joint does not move it.
//!
//! ```text
//! base -pan-> shoulder -lift-> upper_arm -elbow-> lower_arm -flex-> wrist -roll-> gripper -+-> gripper_frame (TCP)
//!                                                                                        +-jaw-> moving_jaw
//! ```

// The description states its angles rounded (3.14159, 1.5708); keep them as published.
#![allow(clippy::approx_constant)]

/// Number of arm joints (the gripper jaw is not one of them).
pub const ARM_JOINTS: usize = 5;

/// Joint names in the servo-id order (ids 1..5; the jaw is id 6).
pub const JOINT_NAMES: [&str; ARM_JOINTS] = [
    "shoulder_pan",
    "shoulder_lift",
    "elbow_flex",
    "wrist_flex",
    "wrist_roll",
];

/// A fixed frame placement: translation in metres, then roll-pitch-yaw in radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Origin {
    pub xyz_m: [f64; 3],
    pub rpy_rad: [f64; 3],
}

/// Origins of the five arm joints, each in its parent link's frame.
pub const JOINT_ORIGINS: [Origin; ARM_JOINTS] = [
    // shoulder_pan: base -> shoulder
    Origin {
        xyz_m: [0.038_835_3, -8.976_57e-9, 0.0624],
        rpy_rad: [3.14159, 4.182_53e-17, -3.14159],
    },
    // shoulder_lift: shoulder -> upper_arm
    Origin {
        xyz_m: [-0.030_399_2, -0.018_277_8, -0.0542],
        rpy_rad: [-1.5708, -1.5708, 0.0],
    },
    // elbow_flex: upper_arm -> lower_arm
    Origin {
        xyz_m: [-0.11257, -0.028, 1.737_63e-16],
        rpy_rad: [-3.636_08e-16, 8.743_01e-16, 1.5708],
    },
    // wrist_flex: lower_arm -> wrist
    Origin {
        xyz_m: [-0.1349, 0.0052, 3.623_55e-17],
        rpy_rad: [4.024_56e-15, 8.673_62e-16, -1.5708],
    },
    // wrist_roll: wrist -> gripper
    Origin {
        xyz_m: [5.551_12e-17, -0.0611, 0.0181],
        rpy_rad: [1.5708, 0.048_679_5, 3.14159],
    },
];

/// The jaw joint: gripper -> moving_jaw.
pub const JAW_ORIGIN: Origin = Origin {
    xyz_m: [0.0202, 0.0188, -0.0234],
    rpy_rad: [1.5708, -5.242_84e-8, -1.415_53e-15],
};

/// The tool centre point (`gripper_frame`), fixed in the gripper link.
pub const TCP_ORIGIN: Origin = Origin {
    xyz_m: [-0.0079, -0.000_218_121, -0.098_127_4],
    rpy_rad: [0.0, 3.14159, 0.0],
};
