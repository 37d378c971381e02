//! The interface types as the host uses them: the loop, traces, reports and the checks speak
//! these, whatever interface version a program implements.
//!
//! They are the newest version's (`hymes:program@0.4.0`, `wit/v0.4.0`) wherever its wire type
//! serves the host as it is: memories, stages, constraints, judgments, rewards, patches. Four are
//! the host's own, because the host keeps together what the newer wire splits or because traces
//! written before a field existed must still read:
//! - [`Keypoint`], [`Observation`] and [`Evidence`] carry each keypoint with its name (0.2.0 and
//!   newer send names once, in `sync`, and keypoints unnamed in the names' order: 0.4.0 as the
//!   columns of one `sightings`, and the evidence's proprioception as a `proprio-window`);
//! - [`VlmVerdict`] has `asked_at`, which traces older than format 3 lack (read as 0).
//!
//! Older versions' values are converted to and from these at the program boundary
//! (`crate::versions`); traces serialise these with serde.

pub use crate::versions::v0_4_0::hymes::program::types::{
    Binding, Chunk, Constraint, Counter, GripperState, Judgment, Latch, Memory, MemoryPatch,
    ProgramReward, Proprio, ProprioCheck, RewardValue, Sphere, Stage, StepRange, Steps, Target,
    Term, TermKind, Trajectory, Value, Vec3, Verification, Via,
};

/// A named scene point as perception grounded it (a detector on a real robot, the simulator's
/// ground truth with noise in the arena).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Keypoint {
    /// Symbolic name, e.g. "butter", "plate 2", "button 1". Unique within an observation.
    pub name: String,
    /// Last grounded position. When `visible` is false, this is the last known position.
    pub position: Vec3,
    /// Whether perception sees the point in this frame (false when occluded or removed).
    pub visible: bool,
    /// Detector confidence in 0..1.
    pub confidence: f32,
}

/// What the program sees at a control step (o_t).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Observation {
    /// Control step index, from 0 at the episode start.
    pub step: u32,
    /// Time since the episode start, seconds.
    pub time_s: f64,
    pub proprio: Proprio,
    /// Grounded keypoints, in a stable order chosen by the host.
    pub keypoints: Vec<Keypoint>,
    /// Text that perception read from the scene (a cue card) in this frame, if any.
    pub cue: Option<String>,
}

/// A VLM's answer to the active stage's question about up to five recent frames.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VlmVerdict {
    pub question: String,
    /// The control step the question was asked at (its frames end there); 0 in traces older than
    /// format 3, which did not record it. Programs for 0.1.0 and 0.2.0 do not get it.
    #[serde(default)]
    pub asked_at: u32,
    /// True when the VLM judged the stage complete.
    pub done: bool,
    /// Its confidence in 0..1, when the backend reports one.
    pub confidence: f32,
}

/// What `verify` judges from: the verification window W_t.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Evidence {
    /// Control step of this query.
    pub step: u32,
    /// Recent proprioception, oldest first; the last entry is the latest.
    pub proprio: Vec<Proprio>,
    /// The action chunks executed in the window, oldest first.
    pub chunks: Vec<Chunk>,
    /// Latest grounded keypoints.
    pub keypoints: Vec<Keypoint>,
    /// The VLM verdict for this query, when the VLM has answered one.
    pub vlm: Option<VlmVerdict>,
}
