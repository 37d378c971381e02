//! The scorer: a simulator's ground truth, for its metrics, a simulated VLM and a scripted expert.
//! The loop hands nothing from here to a program or a policy.

/// What a camera-grounded judge could tell about a stage right now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VlmTruth {
    /// What the stage asks is in view; whether it is done.
    Visible { done: bool },
    /// The thing the stage concerns is hidden (inside a closed container, out of view): a judge
    /// looking at the frames cannot tell.
    Occluded,
    /// The stage asks about history the frames do not show (how many pours or presses so far):
    /// a judge looking at them cannot tell.
    Unseen,
    /// The scorer has no ground truth for this stage.
    Unknown,
}

/// Ground truth of one simulated episode.
pub trait Scorer {
    /// The task's ordered stages with whether each is complete (completed in order).
    fn stages(&self) -> Vec<(String, bool)>;
    /// Whether each stage's own check holds right now, in the order of [`Scorer::stages`]: not
    /// latched (an object picked and then dropped is complete but no longer held). The
    /// oracle-memory judge reads it. Default: the completion itself, for a scorer that keeps no
    /// such state.
    fn stages_now(&self) -> Vec<bool> {
        self.stages().into_iter().map(|(_, done)| done).collect()
    }
    /// Cumulative success rate of the episode so far: ordered stages completed / stages, 0..1.
    fn csr(&self) -> f64;
    /// The task's goal predicate (a finished task) holds now. TSR is this at the episode's end.
    fn goal_reached(&self) -> bool;
    /// The index of the first stage whose decision needs memory (EVALUATION.md rule 3): a failed
    /// episode that stalls before it failed at a motion. The number of stages when that decision
    /// comes after the last one (stopping after a single pour); `None` when the task keeps its
    /// state in view (no aliasing witness) or the scorer does not know (a real robot). Reports
    /// only.
    fn memory_stage(&self) -> Option<usize> {
        None
    }
    /// What a judge looking at the cameras now could tell about the stage named `stage`: whether
    /// its check holds in the scene now, not the latched progress (EVALUATION.md rule 5).
    fn vlm_truth(&self, stage: &str) -> VlmTruth;
    /// A scripted privileged expert's next `rows` action rows from the state now (the world is
    /// not changed), when the simulator has one.
    fn expert(&mut self, rows: usize) -> Option<Vec<f64>>;
}
