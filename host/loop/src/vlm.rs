//! VLM backends. A query is asked at one control step and answered at a later one: the loop polls
//! for answers and carries on with proprioception meanwhile.

use hymes_env::VlmTruth;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A completion question about the active stage.
#[derive(Debug, Clone, PartialEq)]
pub struct VlmQuery {
    /// Control step at which it was asked.
    pub step: u32,
    /// Plan index of the stage it is about.
    pub stage: u32,
    /// The stage's question, e.g. "Is the butter on plate 2?".
    pub question: String,
    /// Up to five recent frames, oldest first, PNG-encoded (a simulated VLM ignores them).
    pub frames: Vec<Vec<u8>>,
    /// What a camera-grounded judge could tell now (the scorer's), for a simulated VLM only; a
    /// real backend ignores it.
    pub truth: VlmTruth,
}

/// An answer, delivered at some step after the query.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VlmAnswer {
    pub asked_step: u32,
    pub answered_step: u32,
    pub stage: u32,
    pub question: String,
    /// None when the backend could not answer (no truth for a simulated VLM, an error for a real
    /// one); `note` says why.
    pub done: Option<bool>,
    pub note: String,
}

/// A VLM that answers completion questions asynchronously.
pub trait Vlm {
    /// Ask; never blocks.
    fn ask(&mut self, query: VlmQuery);
    /// Answers that have arrived by `step`, in the order they arrived.
    fn poll(&mut self, step: u32) -> Vec<VlmAnswer>;
}

/// Error model of the simulated VLM.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VlmErrorModel {
    /// Probability of answering "done" when the stage is not complete.
    pub false_positive: f64,
    /// Probability of answering "not done" when the stage is complete.
    pub false_negative: f64,
    /// Control steps between a question and its answer.
    pub latency_steps: u32,
}

impl Default for VlmErrorModel {
    /// Roughly an 8B VLM at 1 s a query with a 10 Hz loop.
    fn default() -> Self {
        VlmErrorModel {
            false_positive: 0.05,
            false_negative: 0.15,
            latency_steps: 10,
        }
    }
}

/// A VLM for the arena: reads the ground truth through a seeded error model.
#[derive(Debug, Clone)]
pub struct SimulatedVlm {
    model: VlmErrorModel,
    rng: ChaCha8Rng,
    pending: Vec<VlmAnswer>,
}

impl SimulatedVlm {
    pub fn new(model: VlmErrorModel, seed: u64) -> SimulatedVlm {
        SimulatedVlm {
            model,
            rng: ChaCha8Rng::seed_from_u64(seed),
            pending: Vec::new(),
        }
    }
}

impl Vlm for SimulatedVlm {
    fn ask(&mut self, query: VlmQuery) {
        // Draw at ask time so answers do not depend on when the loop polls.
        let flip: f64 = self.rng.random();
        let (done, note) = match query.truth {
            VlmTruth::Visible { done: true } => {
                (Some(flip >= self.model.false_negative), "simulated")
            }
            VlmTruth::Visible { done: false } => {
                (Some(flip < self.model.false_positive), "simulated")
            }
            VlmTruth::Occluded => (None, "simulated VLM: the stage's object is out of view"),
            VlmTruth::Unknown => (None, "simulated VLM has no ground truth for this question"),
        };
        self.pending.push(VlmAnswer {
            asked_step: query.step,
            answered_step: query.step.saturating_add(self.model.latency_steps),
            stage: query.stage,
            question: query.question,
            done,
            note: note.into(),
        });
    }

    fn poll(&mut self, step: u32) -> Vec<VlmAnswer> {
        let (ready, waiting) = self
            .pending
            .drain(..)
            .partition(|a| a.answered_step <= step);
        self.pending = waiting;
        ready
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn query(step: u32, truth: bool) -> VlmQuery {
        VlmQuery {
            step,
            stage: 0,
            question: "done?".into(),
            frames: vec![],
            truth: VlmTruth::Visible { done: truth },
        }
    }

    #[test]
    fn answers_arrive_after_the_latency() {
        let model = VlmErrorModel {
            false_positive: 0.0,
            false_negative: 0.0,
            latency_steps: 3,
        };
        let mut vlm = SimulatedVlm::new(model, 1);
        vlm.ask(query(10, true));
        assert!(vlm.poll(12).is_empty());
        let answers = vlm.poll(13);
        assert_eq!(answers.len(), 1);
        assert_eq!(answers[0].done, Some(true));
        assert!(vlm.poll(20).is_empty());
    }

    #[test]
    fn error_rates_match_the_model_and_the_seed_fixes_them() {
        let model = VlmErrorModel {
            false_positive: 0.1,
            false_negative: 0.3,
            latency_steps: 0,
        };
        let rates = |seed| {
            let mut vlm = SimulatedVlm::new(model, seed);
            let n = 4000;
            for i in 0..n {
                vlm.ask(query(i, i % 2 == 0));
            }
            let answers = vlm.poll(n);
            let fp = answers
                .iter()
                .filter(|a| a.asked_step % 2 == 1 && a.done == Some(true))
                .count();
            let fneg = answers
                .iter()
                .filter(|a| a.asked_step % 2 == 0 && a.done == Some(false))
                .count();
            (fp as f64 / f64::from(n / 2), fneg as f64 / f64::from(n / 2))
        };
        let (fp, fneg) = rates(7);
        assert!((fp - 0.1).abs() < 0.03, "fp {fp}");
        assert!((fneg - 0.3).abs() < 0.04, "fn {fneg}");
        assert_eq!(rates(7), rates(7));
        assert_ne!(rates(7), rates(8));
    }

    #[test]
    fn no_truth_means_no_answer() {
        let mut vlm = SimulatedVlm::new(
            VlmErrorModel {
                latency_steps: 0,
                ..VlmErrorModel::default()
            },
            0,
        );
        vlm.ask(VlmQuery {
            step: 0,
            stage: 0,
            question: "?".into(),
            frames: vec![],
            truth: VlmTruth::Unknown,
        });
        assert_eq!(vlm.poll(0)[0].done, None);
    }
}
