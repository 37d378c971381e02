//! VLM backends. A query is asked at one control step and answered at a later one: the loop polls
//! for answers and carries on with proprioception meanwhile. An answer describes the frames at
//! the step it was asked (`asked_step`), whenever it arrives.

use std::collections::BTreeMap;

use hymes_env::VlmTruth;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A completion question about the active stage.
#[derive(Debug, Clone, PartialEq)]
pub struct VlmQuery {
    /// Control step at which it was asked.
    pub step: u32,
    /// The environment's step then (what a program knows as `observation.step`): the answer's
    /// `asked_at`, handed to programs with the verdict.
    pub asked_at: u32,
    /// Plan index of the stage it is about.
    pub stage: u32,
    /// The stage's question, e.g. "Is the butter on plate 2?".
    pub question: String,
    /// Up to five recent frames, oldest first, PNG-encoded (a simulated VLM ignores them).
    pub frames: Vec<Vec<u8>>,
    /// What a judge looking at the camera at `step` could tell (the scorer's
    /// [`vlm_truth`](hymes_env::Scorer::vlm_truth) for the stage), for a simulated VLM only; a
    /// real backend ignores it.
    pub truth: VlmTruth,
}

/// An answer, delivered at some step after the query.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VlmAnswer {
    /// The control step the question was asked at: the answer describes the frames of that step.
    pub asked_step: u32,
    /// The environment's step then (the query's `asked_at`); 0 in traces written before
    /// interface 0.3.0.
    #[serde(default)]
    pub asked_at: u32,
    pub answered_step: u32,
    pub stage: u32,
    pub question: String,
    /// None when the backend could not answer (no ground truth for a simulated VLM, an error for
    /// a real one); `note` says why.
    pub done: Option<bool>,
    /// The backend's confidence in `done`, 0..1 (0 without an answer). Traces written before
    /// confidences were recorded read as 1.
    #[serde(default = "one")]
    pub confidence: f32,
    pub note: String,
}

fn one() -> f32 {
    1.0
}

/// A VLM that answers completion questions asynchronously.
pub trait Vlm {
    /// Ask; never blocks.
    fn ask(&mut self, query: VlmQuery);
    /// Answers that have arrived by `step`, in the order they arrived.
    fn poll(&mut self, step: u32) -> Vec<VlmAnswer>;
}

/// Error model of the simulated VLM (rule 5: it answers from what a camera could see when asked,
/// its errors are correlated in time, its confidence is reported).
///
/// A visible stage is judged through a two-state chain per episode and per question: judging
/// well (the answer is right) or misjudging (the answer is wrong). Its stationary share of
/// misjudging is `false_positive` while the stage is not done and `false_negative` while it is;
/// misjudging spells last `error_persistence` queries on average (at least `1 / (1 - rate)`, the
/// spell length of independent errors: `error_persistence` <= that gives independent errors).
/// An occluded stage, or one whose check is history the frames do not show (how many pours so
/// far: [`VlmTruth::Unseen`]), gets a guess: done with probability `occluded_done`, at a low
/// confidence, whatever the truth.
/// Confidences are uniform in their `[low, high]` range.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct VlmErrorModel {
    /// Long-run probability of answering "done" when the stage is not complete (and visible).
    pub false_positive: f64,
    /// Long-run probability of answering "not done" when the stage is complete (and visible).
    pub false_negative: f64,
    /// Control steps between a question and its answer.
    pub latency_steps: u32,
    /// Mean length of a misjudging spell, in queries about the same question.
    pub error_persistence: f64,
    /// Probability that a guess about an occluded (or unseen) stage says "done".
    pub occluded_done: f64,
    /// Confidence of a right answer about a visible stage.
    pub confidence_right: [f32; 2],
    /// Confidence of a wrong answer about a visible stage.
    pub confidence_wrong: [f32; 2],
    /// Confidence of a guess about an occluded (or unseen) stage.
    pub confidence_occluded: [f32; 2],
}

impl Default for VlmErrorModel {
    /// Roughly an 8B VLM at 1 s a query with a 10 Hz loop.
    fn default() -> Self {
        VlmErrorModel {
            false_positive: 0.05,
            false_negative: 0.15,
            latency_steps: 10,
            error_persistence: 4.0,
            occluded_done: 0.2,
            confidence_right: [0.7, 0.99],
            confidence_wrong: [0.5, 0.9],
            confidence_occluded: [0.1, 0.35],
        }
    }
}

impl VlmErrorModel {
    /// The chain's probability of staying in the same state regardless of the fresh draw
    /// (rho): next misjudging = rho * misjudging now + (1 - rho) * Bernoulli(rate), so the
    /// stationary rate is `rate` and a misjudging spell lasts 1 / ((1 - rho)(1 - rate)).
    fn carry_over(&self, rate: f64) -> f64 {
        if rate >= 1.0 {
            return 0.0;
        }
        let persistence = if self.error_persistence.is_finite() {
            self.error_persistence
        } else {
            1.0
        };
        (1.0 - 1.0 / (persistence * (1.0 - rate))).clamp(0.0, 1.0)
    }
}

/// One question's error process.
#[derive(Debug, Clone)]
struct Chain {
    rng: ChaCha8Rng,
    /// None before the first visible query (then drawn from the stationary rate).
    misjudging: Option<bool>,
}

/// A VLM for simulators: answers from the scorer's [`VlmTruth`] through a seeded error model.
#[derive(Debug, Clone)]
pub struct SimulatedVlm {
    model: VlmErrorModel,
    seed: u64,
    chains: BTreeMap<(u32, String), Chain>,
    pending: Vec<VlmAnswer>,
}

impl SimulatedVlm {
    /// A simulated VLM whose every answer follows from `seed` and the queries (each question's
    /// chain has its own stream, so one question's answers do not depend on the others').
    pub fn new(model: VlmErrorModel, seed: u64) -> SimulatedVlm {
        SimulatedVlm {
            model,
            seed,
            chains: BTreeMap::new(),
            pending: Vec::new(),
        }
    }

    /// The error model.
    pub fn model(&self) -> &VlmErrorModel {
        &self.model
    }
}

fn uniform(rng: &mut ChaCha8Rng, [low, high]: [f32; 2]) -> f32 {
    let u: f32 = rng.random();
    (low + (high - low) * u).clamp(0.0, 1.0)
}

fn stream(seed: u64, stage: u32, question: &str) -> u64 {
    // FNV-1a over the stage and the question, mixed with the seed: stable across machines.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in stage.to_le_bytes().iter().chain(question.as_bytes()) {
        h = (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3);
    }
    seed ^ h.rotate_left(29)
}

impl Vlm for SimulatedVlm {
    fn ask(&mut self, query: VlmQuery) {
        // Drawn at ask time from the truth at the asked step: answers do not depend on when the
        // loop polls.
        let model = self.model;
        let seed = self.seed;
        let chain = self
            .chains
            .entry((query.stage, query.question.clone()))
            .or_insert_with(|| Chain {
                rng: ChaCha8Rng::seed_from_u64(stream(seed, query.stage, &query.question)),
                misjudging: None,
            });
        // Three draws per query whatever the truth, so a question's stream stays aligned.
        let (u_state, u_guess) = (chain.rng.random::<f64>(), chain.rng.random::<f64>());
        let (done, confidence, note) = match query.truth {
            VlmTruth::Visible { done } => {
                let rate = if done {
                    model.false_negative
                } else {
                    model.false_positive
                }
                .clamp(0.0, 1.0);
                let fresh = u_state < rate;
                let misjudging = match chain.misjudging {
                    // rho of the time the state carries over, else a fresh draw at the rate.
                    Some(now) if u_guess < model.carry_over(rate) => now,
                    _ => fresh,
                };
                chain.misjudging = Some(misjudging);
                let range = if misjudging {
                    model.confidence_wrong
                } else {
                    model.confidence_right
                };
                (
                    Some(done != misjudging),
                    uniform(&mut chain.rng, range),
                    "simulated",
                )
            }
            VlmTruth::Occluded | VlmTruth::Unseen => {
                let guess = u_guess < model.occluded_done;
                (
                    Some(guess),
                    uniform(&mut chain.rng, model.confidence_occluded),
                    if query.truth == VlmTruth::Occluded {
                        "simulated: what the stage concerns is out of sight (a guess)"
                    } else {
                        "simulated: the frames do not show the history the stage asks about (a guess)"
                    },
                )
            }
            VlmTruth::Unknown => {
                let _ = chain.rng.random::<f32>();
                (
                    None,
                    0.0,
                    "simulated VLM has no ground truth for this question",
                )
            }
        };
        self.pending.push(VlmAnswer {
            asked_step: query.step,
            asked_at: query.asked_at,
            answered_step: query.step.saturating_add(model.latency_steps),
            stage: query.stage,
            question: query.question,
            done,
            confidence,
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

    fn query(step: u32, truth: VlmTruth) -> VlmQuery {
        VlmQuery {
            step,
            asked_at: step * 4,
            stage: 0,
            question: "done?".into(),
            frames: vec![],
            truth,
        }
    }

    fn visible(done: bool) -> VlmTruth {
        VlmTruth::Visible { done }
    }

    fn model(fp: f64, fneg: f64, persistence: f64) -> VlmErrorModel {
        VlmErrorModel {
            false_positive: fp,
            false_negative: fneg,
            latency_steps: 0,
            error_persistence: persistence,
            ..VlmErrorModel::default()
        }
    }

    /// `n` answers to the same question about a stage whose truth stays `truth`.
    fn answers(model: VlmErrorModel, seed: u64, truth: VlmTruth, n: u32) -> Vec<VlmAnswer> {
        let mut vlm = SimulatedVlm::new(model, seed);
        for i in 0..n {
            vlm.ask(query(i, truth));
        }
        vlm.poll(u32::MAX)
    }

    #[test]
    fn answers_arrive_after_the_latency_and_keep_their_asked_step() {
        let mut vlm = SimulatedVlm::new(
            VlmErrorModel {
                latency_steps: 3,
                ..model(0.0, 0.0, 4.0)
            },
            1,
        );
        vlm.ask(query(10, visible(true)));
        assert!(vlm.poll(12).is_empty());
        let answers = vlm.poll(13);
        assert_eq!(answers.len(), 1);
        assert_eq!((answers[0].asked_step, answers[0].answered_step), (10, 13));
        assert_eq!(answers[0].asked_at, 40, "the environment's step when asked");
        assert_eq!(answers[0].done, Some(true));
        assert!(answers[0].confidence >= 0.7);
        assert!(vlm.poll(20).is_empty());
    }

    #[test]
    fn long_run_error_rates_match_the_model() {
        for persistence in [1.0, 4.0] {
            let m = model(0.1, 0.3, persistence);
            let n = 40_000;
            let fp = answers(m, 7, visible(false), n)
                .iter()
                .filter(|a| a.done == Some(true))
                .count() as f64
                / f64::from(n);
            let fneg = answers(m, 7, visible(true), n)
                .iter()
                .filter(|a| a.done == Some(false))
                .count() as f64
                / f64::from(n);
            assert!(
                (fp - 0.1).abs() < 0.02,
                "fp {fp} at persistence {persistence}"
            );
            assert!(
                (fneg - 0.3).abs() < 0.03,
                "fn {fneg} at persistence {persistence}"
            );
        }
        let d = VlmErrorModel::default();
        assert_eq!(
            (d.false_positive, d.false_negative, d.latency_steps),
            (0.05, 0.15, 10)
        );
        assert_eq!(d.error_persistence, 4.0);
    }

    /// P(wrong), P(wrong | the previous answer was wrong), and the mean misjudging spell.
    fn correlation(persistence: f64) -> (f64, f64, f64) {
        let a = answers(model(0.05, 0.15, persistence), 3, visible(true), 60_000);
        let wrong: Vec<bool> = a.iter().map(|a| a.done == Some(false)).collect();
        let marginal = wrong.iter().filter(|w| **w).count() as f64 / wrong.len() as f64;
        let after_wrong: Vec<bool> = wrong.windows(2).filter(|p| p[0]).map(|p| p[1]).collect();
        let conditional =
            after_wrong.iter().filter(|w| **w).count() as f64 / after_wrong.len() as f64;
        let spells = wrong.windows(2).filter(|p| p[0] && !p[1]).count().max(1);
        let spell = wrong.iter().filter(|w| **w).count() as f64 / spells as f64;
        (marginal, conditional, spell)
    }

    #[test]
    fn errors_are_correlated_in_time() {
        let (marginal, conditional, spell) = correlation(4.0);
        assert!((marginal - 0.15).abs() < 0.03, "marginal {marginal}");
        assert!(
            conditional > 0.6,
            "P(wrong | wrong) {conditional} vs {marginal}"
        );
        assert!((spell - 4.0).abs() < 0.5, "spell {spell}");
        // Persistence 1: independent errors.
        let (marginal, conditional, _) = correlation(1.0);
        assert!(
            (conditional - marginal).abs() < 0.03,
            "P(wrong | wrong) {conditional} vs {marginal}"
        );
    }

    #[test]
    fn an_occluded_stage_gets_a_low_confidence_guess_not_the_truth() {
        let n = 4000;
        let occluded = answers(VlmErrorModel::default(), 5, VlmTruth::Occluded, n);
        // The stage is done, but hidden: the share of "done" is the guess rate, far from 1.
        let yes = occluded.iter().filter(|a| a.done == Some(true)).count() as f64 / f64::from(n);
        assert!((yes - 0.2).abs() < 0.03, "share of done {yes}");
        assert!(
            occluded
                .iter()
                .all(|a| (0.1..=0.35).contains(&a.confidence))
        );
        let seen = answers(VlmErrorModel::default(), 5, visible(true), n);
        let mean = |a: &[VlmAnswer]| {
            a.iter().map(|a| f64::from(a.confidence)).sum::<f64>() / a.len() as f64
        };
        assert!(mean(&occluded) < 0.3 && mean(&seen) > 0.75);
        // Wrong answers are less confident on average than right ones.
        let (right, wrong): (Vec<VlmAnswer>, Vec<VlmAnswer>) =
            seen.into_iter().partition(|a| a.done == Some(true));
        assert!(mean(&wrong) < mean(&right) - 0.1);
        assert!(wrong.iter().all(|a| (0.5..=0.9).contains(&a.confidence)));
        assert!(right.iter().all(|a| (0.7..=0.99).contains(&a.confidence)));
    }

    #[test]
    fn no_truth_means_no_answer() {
        let a = answers(VlmErrorModel::default(), 0, VlmTruth::Unknown, 1);
        assert_eq!((a[0].done, a[0].confidence), (None, 0.0));
    }

    #[test]
    fn the_seed_fixes_every_answer() {
        let run = |seed| {
            let mut vlm = SimulatedVlm::new(model(0.1, 0.3, 4.0), seed);
            for i in 0..500 {
                let truth = match i % 5 {
                    0 => VlmTruth::Occluded,
                    1 | 2 => visible(true),
                    _ => visible(false),
                };
                vlm.ask(VlmQuery {
                    stage: i % 2,
                    question: format!("q{}", i % 3),
                    ..query(i, truth)
                });
            }
            vlm.poll(500)
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
        // One question's answers do not depend on the other questions asked in between.
        let lone = answers(model(0.1, 0.3, 4.0), 9, visible(true), 50);
        let mut vlm = SimulatedVlm::new(model(0.1, 0.3, 4.0), 9);
        for i in 0..50 {
            vlm.ask(query(i, visible(true)));
            vlm.ask(VlmQuery {
                question: "other?".into(),
                ..query(i, visible(false))
            });
        }
        let mixed: Vec<VlmAnswer> = vlm
            .poll(50)
            .into_iter()
            .filter(|a| a.question == "done?")
            .collect();
        assert_eq!(lone, mixed);
    }

    #[test]
    fn a_model_without_the_new_fields_reads_with_their_defaults() {
        let old = r#"{"false_positive": 0.1, "false_negative": 0.2, "latency_steps": 5}"#;
        let m: VlmErrorModel = serde_json::from_str(old).unwrap();
        assert_eq!(
            m,
            VlmErrorModel {
                false_positive: 0.1,
                false_negative: 0.2,
                latency_steps: 5,
                ..VlmErrorModel::default()
            }
        );
        let answer = r#"{"asked_step": 1, "answered_step": 2, "stage": 0, "question": "q",
            "done": true, "note": ""}"#;
        let a: VlmAnswer = serde_json::from_str(answer).unwrap();
        assert_eq!(a.confidence, 1.0);
    }
}
