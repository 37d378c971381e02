//! The end-effector trajectory of a chunk and gradients with respect to it.

use nalgebra::Vector3;

/// The end-effector path of one action chunk: one tool-centre-point position (metres, robot base
/// frame) and one gripper opening (0 closed .. 1 open) per chunk step. `gripper` is empty when the
/// action space has no gripper channel.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    pub ee: Vec<Vector3<f64>>,
    pub gripper: Vec<f64>,
}

/// dR/d(trajectory): one vector per end-effector position and one number per gripper opening,
/// laid out as [`Trajectory`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrajectoryGrad {
    pub ee: Vec<Vector3<f64>>,
    pub gripper: Vec<f64>,
}

impl Trajectory {
    /// Number of chunk steps.
    pub fn len(&self) -> usize {
        self.ee.len()
    }

    /// True for a trajectory without steps.
    pub fn is_empty(&self) -> bool {
        self.ee.is_empty()
    }

    /// Whether the action space that produced this trajectory drives a gripper.
    pub fn has_gripper(&self) -> bool {
        !self.gripper.is_empty()
    }
}

impl TrajectoryGrad {
    /// A zero gradient shaped like `trajectory`.
    pub fn zeros_like(trajectory: &Trajectory) -> Self {
        Self {
            ee: vec![Vector3::zeros(); trajectory.ee.len()],
            gripper: vec![0.0; trajectory.gripper.len()],
        }
    }

    /// Zeros shaped like `trajectory`, reusing this gradient's buffers.
    pub fn reset_like(&mut self, trajectory: &Trajectory) {
        self.ee.clear();
        self.ee.resize(trajectory.ee.len(), Vector3::zeros());
        self.gripper.clear();
        self.gripper.resize(trajectory.gripper.len(), 0.0);
    }
}

/// A reward value and its gradient with respect to the trajectory (the WIT `reward-value`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RewardValue {
    pub value: f64,
    pub grad: TrajectoryGrad,
}
