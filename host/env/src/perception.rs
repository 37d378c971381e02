//! Perception: what a detector reports from the cameras. Nothing a camera has not seen exists here.
//!
//! [`SimulatedDetector`] works over any [`Environment`](crate::Environment)'s
//! [`CameraView`]: an item appears the first time it is in view, in the order items were first
//! seen; while in view its position carries Gaussian noise (5 mm by default, per axis, a fresh
//! draw at every step); once out of view it stays at its last reported position, marked not
//! visible, its confidence decaying with the time since it was seen.

use serde::{Deserialize, Serialize};

use crate::CameraView;

/// Default keypoint noise, metres (standard deviation per axis).
pub const DEFAULT_KEYPOINT_NOISE_M: f64 = 0.005;

/// A named scene point as perception reports it (WIT `keypoint`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Keypoint {
    pub name: String,
    /// Position now when visible, else the last reported position.
    pub position_m: [f64; 3],
    pub visible: bool,
    /// Detector confidence in 0..1.
    pub confidence: f32,
}

/// What perception reports at one step.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Percept {
    /// Every item seen so far, in first-seen order.
    pub keypoints: Vec<Keypoint>,
    /// Text on a card in view now.
    pub cue: Option<String>,
}

/// Turns what the cameras show into keypoints.
pub trait Perception {
    /// The percept for `view`, seen at control step `step`.
    fn perceive(&mut self, step: u32, view: &CameraView) -> Percept;
}

/// The simulated detector's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PerceptionConfig {
    /// Standard deviation of the position noise per axis, metres (0 only when asked for).
    pub noise_m: f64,
    /// Confidence of an item in view.
    pub visible_confidence: f32,
    /// Confidence of an item just gone out of view; it halves every `half_life_steps` steps.
    pub hidden_confidence: f32,
    pub half_life_steps: u32,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        PerceptionConfig {
            noise_m: DEFAULT_KEYPOINT_NOISE_M,
            visible_confidence: 0.95,
            hidden_confidence: 0.5,
            half_life_steps: 300,
        }
    }
}

#[derive(Debug, Clone)]
struct Track {
    keypoint: Keypoint,
    last_seen_step: u32,
}

/// A detector over a simulator's camera view: seen-once, last-seen, noisy (see the module docs).
#[derive(Debug, Clone)]
pub struct SimulatedDetector {
    config: PerceptionConfig,
    seed: u64,
    tracks: Vec<Track>,
}

impl SimulatedDetector {
    /// A detector with its own noise stream `seed` (the same seed gives the same noise).
    pub fn new(config: PerceptionConfig, seed: u64) -> Self {
        SimulatedDetector {
            config: PerceptionConfig {
                noise_m: if config.noise_m.is_finite() {
                    config.noise_m.max(0.0)
                } else {
                    0.0
                },
                ..config
            },
            seed,
            tracks: Vec::new(),
        }
    }
}

impl Perception for SimulatedDetector {
    fn perceive(&mut self, step: u32, view: &CameraView) -> Percept {
        for track in &mut self.tracks {
            track.keypoint.visible = false;
        }
        for sighting in &view.in_view {
            let mut p = sighting.position_m;
            if self.config.noise_m > 0.0 {
                for (axis, v) in p.iter_mut().enumerate() {
                    *v +=
                        self.config.noise_m * hashed_normal(self.seed, step, &sighting.name, axis);
                }
            }
            let keypoint = Keypoint {
                name: sighting.name.clone(),
                position_m: p,
                visible: true,
                confidence: self.config.visible_confidence,
            };
            match self
                .tracks
                .iter_mut()
                .find(|t| t.keypoint.name == sighting.name)
            {
                Some(track) => {
                    track.keypoint = keypoint;
                    track.last_seen_step = step;
                }
                None => self.tracks.push(Track {
                    keypoint,
                    last_seen_step: step,
                }),
            }
        }
        let half_life = f64::from(self.config.half_life_steps.max(1));
        for track in &mut self.tracks {
            if !track.keypoint.visible {
                let age = f64::from(step.saturating_sub(track.last_seen_step));
                track.keypoint.confidence = (f64::from(self.config.hidden_confidence)
                    * 0.5f64.powf(age / half_life))
                    as f32;
            }
        }
        Percept {
            keypoints: self.tracks.iter().map(|t| t.keypoint.clone()).collect(),
            cue: view.text.clone(),
        }
    }
}

fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A standard normal draw from a hash of (seed, step, name, axis): repeatable, machine-independent.
fn hashed_normal(seed: u64, step: u32, name: &str, axis: usize) -> f64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    let mut s = seed ^ h.rotate_left(17) ^ (u64::from(step) << 24) ^ axis as u64;
    let u1 = ((splitmix(&mut s) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let u2 = (splitmix(&mut s) >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Sighting;

    fn view(items: &[(&str, [f64; 3])]) -> CameraView {
        CameraView {
            in_view: items
                .iter()
                .map(|(n, p)| Sighting {
                    name: (*n).into(),
                    position_m: *p,
                })
                .collect(),
            text: None,
        }
    }

    #[test]
    fn an_item_exists_only_once_seen_and_is_remembered_where_it_was_reported() {
        let mut d = SimulatedDetector::new(PerceptionConfig::default(), 1);
        let p = d.perceive(0, &view(&[("plate", [0.2, 0.0, 0.01])]));
        assert_eq!(p.keypoints.len(), 1);
        let p = d.perceive(
            1,
            &view(&[("butter", [0.3, 0.1, 0.02]), ("plate", [0.2, 0.0, 0.01])]),
        );
        let names: Vec<&str> = p.keypoints.iter().map(|k| k.name.as_str()).collect();
        assert_eq!(names, ["plate", "butter"], "first-seen order");
        let seen = p.keypoints[1].clone();
        // the butter goes out of view and moves: perception keeps its last report
        let p = d.perceive(2, &view(&[("plate", [0.2, 0.0, 0.01])]));
        let butter = &p.keypoints[1];
        assert!(!butter.visible);
        assert_eq!(butter.position_m, seen.position_m);
        assert!(butter.confidence < seen.confidence);
        let later = d.perceive(900, &view(&[]));
        assert!(later.keypoints[1].confidence < butter.confidence);
        assert!(later.keypoints.iter().all(|k| !k.visible));
    }

    #[test]
    fn noise_is_on_by_default_repeatable_and_about_its_size() {
        let truth = [0.25, -0.05, 0.03];
        let mut d = SimulatedDetector::new(PerceptionConfig::default(), 7);
        let errors: Vec<f64> = (0..2000)
            .map(|step| {
                let p = d.perceive(step, &view(&[("cup", truth)]));
                p.keypoints[0].position_m[0] - truth[0]
            })
            .collect();
        let mean = errors.iter().sum::<f64>() / errors.len() as f64;
        let sd =
            (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / errors.len() as f64).sqrt();
        assert!(mean.abs() < 0.0005, "mean {mean}");
        assert!((sd - DEFAULT_KEYPOINT_NOISE_M).abs() < 0.0005, "sd {sd}");
        let again = SimulatedDetector::new(PerceptionConfig::default(), 7)
            .perceive(3, &view(&[("cup", truth)]));
        assert_eq!(
            again,
            SimulatedDetector::new(PerceptionConfig::default(), 7)
                .perceive(3, &view(&[("cup", truth)]))
        );
        let exact = SimulatedDetector::new(
            PerceptionConfig {
                noise_m: 0.0,
                ..PerceptionConfig::default()
            },
            7,
        )
        .perceive(3, &view(&[("cup", truth)]));
        assert_eq!(exact.keypoints[0].position_m, truth);
    }
}
