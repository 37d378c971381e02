//! The values a control step passes between the [`Steering`](super::Steering) core and its
//! driver: the sampled chunk, the rows as the envelope let them through, the state they led to,
//! the VLM traffic a query record keeps.

use hymes_policy::{PolicySpec, Sample, Verdict};
use hymes_runtime::types::Observation;

use crate::vlm::VlmAnswer;

/// A sampled chunk, denormalised (the policy's action columns), with R on it and the lambda it
/// was steered with.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Sampled {
    pub chunk: Vec<f64>,
    pub value: Option<f64>,
    pub lambda: Option<f64>,
}

impl Sampled {
    /// The sampler's `sample` of a policy of `spec`, steered with `lambda`.
    pub(crate) fn new(spec: &PolicySpec, sample: Sample, lambda: Option<f64>) -> Sampled {
        Sampled {
            chunk: spec.actions_of(&spec.normalization.denormalize(&sample.chunk)),
            value: sample.reward,
            lambda,
        }
    }
}

/// The rows of one control step: the chunk as it came (sampled, the expert's or held) and as
/// the envelope let it through.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct StepChunk {
    /// The whole chunk before the envelope.
    pub sampled: Vec<f64>,
    /// The rows to execute, after the envelope.
    pub executed: Vec<f64>,
    pub verdict: Verdict,
    /// R on the sampled chunk and lambda_t (None when nothing steered).
    pub value: Option<f64>,
    pub lambda: Option<f64>,
}

impl StepChunk {
    /// Rows nothing steered and no envelope saw (the arena's expert, an arm held in place).
    pub(crate) fn unsteered(sampled: Vec<f64>, executed: Vec<f64>) -> StepChunk {
        StepChunk {
            sampled,
            executed,
            verdict: Verdict::Passed,
            value: None,
            lambda: None,
        }
    }
}

/// `rows` rows of `dim` numbers repeating `hold` (the action-space row of the arm now): the arm
/// held where it is.
pub(crate) fn held(hold: &[f64], rows: usize, dim: usize) -> Vec<f64> {
    hold.iter().copied().cycle().take(rows * dim).collect()
}

/// What the envelope did, as a step record says it.
pub(crate) fn envelope_note(verdict: &Verdict) -> String {
    match verdict {
        Verdict::Passed => "passed".to_string(),
        Verdict::Clamped { changed } => format!("clamped {changed}"),
        Verdict::Held { reason } => format!("held: {reason}"),
    }
}

/// The state the executed rows led to, as the driver observed it.
#[derive(Debug, Clone)]
pub(crate) struct After {
    pub arena_step: u32,
    pub time_s: f64,
    /// The action-space row of the arm now (SO-101: five joints, then the jaw).
    pub joints: Vec<f64>,
    pub ee_position: [f64; 3],
    pub gripper: f64,
    /// o_{t+1}.
    pub observation: Observation,
    /// A PNG frame of the scene, when the driver records one.
    pub frame: Option<Vec<u8>>,
}

/// The VLM traffic of a step, for its query record (none where no VLM is asked).
#[derive(Debug, Clone, Default)]
pub(crate) struct Traffic {
    pub asked: Option<String>,
    pub answers: Vec<VlmAnswer>,
}
