//! The environment: what the robot senses and does. No ground truth crosses this seam.

use serde::{Deserialize, Serialize};

/// The action space an environment executes (the loop picks the adapter and the safety envelope
/// from it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActionSpace {
    /// SO-101 absolute joint positions: five arm joints then the gripper jaw, radians.
    So101JointPositions,
}

impl ActionSpace {
    /// Numbers in one action row.
    pub fn dim(self) -> usize {
        match self {
            ActionSpace::So101JointPositions => 6,
        }
    }
}

/// The robot's own sensing at one instant: joints, end-effector pose, gripper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Proprio {
    /// Arm joint positions in the arm's joint order, radians.
    pub joints_rad: Vec<f64>,
    /// End-effector (tool centre point) position in the robot base frame, metres.
    pub ee_position_m: [f64; 3],
    /// Gripper opening 0..1, 0 closed.
    pub gripper: f64,
}

/// One named scene point a camera shows right now, where it is. A simulator reports its true
/// position (its cameras' segmentation); a detector turns these into noisy keypoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sighting {
    pub name: String,
    pub position_m: [f64; 3],
    /// The detector's own confidence in this sighting (0..1), where it reports one (a lab's
    /// detector through `hymes serve` or the robot's keypoint socket); without it the tracker
    /// gives an item in view its `visible_confidence`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f32>,
}

impl Sighting {
    /// A sighting without a confidence of its own (a simulator's camera).
    pub fn new(name: impl Into<String>, position_m: [f64; 3]) -> Sighting {
        Sighting {
            name: name.into(),
            position_m,
            confidence: None,
        }
    }
}

/// What the cameras show at one step: the named points in view (anything occluded, removed or
/// out of view is absent) and text a card in view shows. The same visibility decides what the
/// policy's observation contains, so the policy and perception see the same things.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraView {
    pub in_view: Vec<Sighting>,
    /// Text on a card in view (a colour word, a number), as a reader would see it.
    pub text: Option<String>,
}

/// A camera frame, 8-bit RGB, row-major, no padding.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    /// `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

/// The world as the robot meets it: sense, act, nothing else.
pub trait Environment {
    /// What [`execute`](Environment::execute) takes.
    fn action_space(&self) -> ActionSpace;
    /// Control steps executed so far.
    fn step_index(&self) -> u32;
    /// Seconds since the episode started.
    fn time_s(&self) -> f64;
    /// Whether the episode's step limit is reached (nothing more executes).
    fn step_limit_reached(&self) -> bool;
    /// The robot's own sensing now.
    fn proprio(&self) -> Proprio;
    /// The current position in the action space (the row that holds the arm still).
    fn hold(&self) -> Vec<f64>;
    /// The policy's observation now, as its manifest describes it. The instruction is not part
    /// of it: the loop hands the policy the instruction as text beside it.
    fn policy_input(&self) -> Vec<f32>;
    /// What the cameras show now.
    fn camera(&self) -> CameraView;
    /// The scene camera's frame now as PNG bytes, when the environment renders one.
    fn frame_png(&self) -> Option<Vec<u8>>;
    /// The scene camera's frame now as RGB pixels (what a VLA policy reads), when the
    /// environment renders one.
    fn frame_rgb(&self) -> Option<Frame> {
        None
    }
    /// Execute one action row (`action_space().dim()` numbers).
    fn execute(&mut self, row: &[f64]);
    /// Why the environment can execute nothing more (a real arm's bus fault, a stop request), if
    /// so: the loop ends the episode as a failure with it. A simulator never faults.
    fn fault(&self) -> Option<String> {
        None
    }
}
