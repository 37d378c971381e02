//! Perception: what a detector reports from the cameras. Nothing a camera has not seen exists here.
//!
//! [`SimulatedDetector`] works over any [`Environment`](crate::Environment)'s [`CameraView`]. An
//! item appears the first time it is reported, in the order items were first reported; once out
//! of view it stays at its last reported position, marked not visible, its confidence decaying
//! with the time since it was last reported. It errs the way a detector errs, not with noise a
//! program could average away in a few steps (EVALUATION.md rule 1):
//!
//! | error | model (defaults) | what averaging does |
//! |---|---|---|
//! | bias | per episode and object, per axis: N(0, `bias_m`) (5 mm), constant over the episode | nothing |
//! | noise | per object and axis, AR(1) in steps: stationary sd `noise_m` (5 mm), lag-one correlation `noise_correlation` (0.9) | little: ~20 steps of samples make one independent draw |
//! | missed detection | an in-view item is not reported visible with probability `miss_rate` (5 %) a step | it looks out of view: last report kept, not visible |
//! | false sighting | a tracked item out of view or missed is reported visible with probability `false_sighting_rate` (1 %) a step | a wrong position at full confidence |
//!
//! Details:
//! - Every draw is a hash of (detector seed, object name, what is drawn, step): repeatable and
//!   independent of batching and of the other objects. The AR(1) keeps one state per object, the
//!   error and the step it was drawn at; it advances whenever the object is in view (missed or
//!   not), over a gap of `d` steps by `e <- r^d e + sqrt(1 - r^(2d)) noise_m z`, so its law at any
//!   step is the stationary one and its correlation is `r` per step (perception runs at every
//!   executed step). An object first in view late starts from the stationary distribution.
//!   Perceiving the same step twice reports the same.
//! - A missed item never reported before stays unreported (it does not exist yet).
//! - A false sighting is the track's last genuine report moved 2 to 6 cm in the horizontal plane
//!   (a uniform direction): the wrong blob a real detector latches onto near where it last saw
//!   the object. It is what the detector reports, so the track keeps it as its last report until
//!   the next genuine sighting; offsets are from the last genuine report and do not compound.
//! - `noise_m` and `bias_m` 0 give exact positions for every genuine sighting (the rates still
//!   apply unless they are 0 too; [`PerceptionConfig::exact`] sets everything to 0).

use serde::{Deserialize, Serialize};

use crate::CameraView;

/// Default keypoint noise, metres: the stationary standard deviation per axis of the detector's
/// correlated error, and the standard deviation per axis of its per-object bias.
pub const DEFAULT_KEYPOINT_NOISE_M: f64 = 0.005;

/// A false sighting lies this far from the track's last genuine report, metres (horizontal).
const FALSE_OFFSET_M: [f64; 2] = [0.02, 0.06];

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
    /// Every item reported so far, in first-reported order.
    pub keypoints: Vec<Keypoint>,
    /// Text on a card in view now.
    pub cue: Option<String>,
}

/// Turns what the cameras show into keypoints.
pub trait Perception {
    /// The percept for `view`, seen at control step `step`.
    fn perceive(&mut self, step: u32, view: &CameraView) -> Percept;
}

/// The simulated detector's settings (see the module docs for the error model).
///
/// Fields added after the first reports read as 0 when absent: what those reports ran (fresh
/// independent noise, no bias, no missed or false detections).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PerceptionConfig {
    /// Stationary standard deviation of the correlated position error per axis, metres.
    pub noise_m: f64,
    /// Standard deviation per axis of the per-episode, per-object bias, metres.
    #[serde(default)]
    pub bias_m: f64,
    /// Lag-one correlation of the position error, per step (0: a fresh draw every step).
    #[serde(default)]
    pub noise_correlation: f64,
    /// Probability that an item in view is not reported visible at a step.
    #[serde(default)]
    pub miss_rate: f64,
    /// Probability that a tracked item out of view (or missed) is reported visible, at a wrong
    /// position, at a step.
    #[serde(default)]
    pub false_sighting_rate: f64,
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
            bias_m: DEFAULT_KEYPOINT_NOISE_M,
            noise_correlation: 0.9,
            miss_rate: 0.05,
            false_sighting_rate: 0.01,
            visible_confidence: 0.95,
            hidden_confidence: 0.5,
            half_life_steps: 300,
        }
    }
}

impl PerceptionConfig {
    /// The default detector with bias and noise scale `noise_m` (the rates stay).
    pub fn with_noise(noise_m: f64) -> Self {
        PerceptionConfig {
            noise_m,
            bias_m: noise_m,
            ..PerceptionConfig::default()
        }
    }

    /// A detector that reports exactly what the camera shows: no noise, bias, misses or false
    /// sightings (tests, replays).
    pub fn exact() -> Self {
        PerceptionConfig {
            noise_m: 0.0,
            bias_m: 0.0,
            noise_correlation: 0.0,
            miss_rate: 0.0,
            false_sighting_rate: 0.0,
            ..PerceptionConfig::default()
        }
    }

    /// The detector before it erred like one: fresh independent noise of `noise_m` every step,
    /// no bias, no missed or false detections (what reports and traces without the newer fields
    /// ran).
    pub fn independent_noise(noise_m: f64) -> Self {
        PerceptionConfig {
            noise_m,
            ..PerceptionConfig::exact()
        }
    }

    /// Out-of-range numbers clamped: scales finite and >= 0, the correlation and rates in 0..=1.
    fn sanitised(self) -> Self {
        let scale = |x: f64| if x.is_finite() { x.max(0.0) } else { 0.0 };
        let unit = |x: f64| {
            if x.is_finite() {
                x.clamp(0.0, 1.0)
            } else {
                0.0
            }
        };
        PerceptionConfig {
            noise_m: scale(self.noise_m),
            bias_m: scale(self.bias_m),
            noise_correlation: unit(self.noise_correlation),
            miss_rate: unit(self.miss_rate),
            false_sighting_rate: unit(self.false_sighting_rate),
            ..self
        }
    }
}

/// One reported item.
#[derive(Debug, Clone)]
struct Track {
    /// What was reported last (a false sighting included).
    keypoint: Keypoint,
    /// The step of the last report marked visible.
    last_seen_step: u32,
    /// The last genuine report's position (false sightings are offsets from it).
    anchor_m: [f64; 3],
}

/// One object's correlated error: its value and the step it was drawn at.
#[derive(Debug, Clone)]
struct Error {
    name: String,
    error_m: [f64; 3],
    step: u32,
}

/// A detector over a simulator's camera view: seen-once, last-seen, biased, correlated, missing
/// and false sightings (see the module docs).
#[derive(Debug, Clone)]
pub struct SimulatedDetector {
    config: PerceptionConfig,
    seed: u64,
    tracks: Vec<Track>,
    errors: Vec<Error>,
}

impl SimulatedDetector {
    /// A detector with its own error stream `seed` (the same seed gives the same errors).
    pub fn new(config: PerceptionConfig, seed: u64) -> Self {
        SimulatedDetector {
            config: config.sanitised(),
            seed,
            tracks: Vec::new(),
            errors: Vec::new(),
        }
    }

    /// The settings in use (out-of-range numbers clamped).
    pub fn config(&self) -> &PerceptionConfig {
        &self.config
    }

    /// The correlated error of `name` at `step`, advancing its AR(1).
    fn noise(&mut self, name: &str, step: u32) -> [f64; 3] {
        let (seed, c) = (self.seed, self.config);
        let draw = |axis: usize| c.noise_m * normal(seed, name, Draw::Noise(axis), step);
        match self.errors.iter_mut().find(|e| e.name == name) {
            Some(e) => {
                let gap = step.saturating_sub(e.step);
                if gap > 0 {
                    let carry = c.noise_correlation.powf(f64::from(gap));
                    let fresh = (1.0 - carry * carry).max(0.0).sqrt();
                    for (axis, v) in e.error_m.iter_mut().enumerate() {
                        *v = carry * *v + fresh * draw(axis);
                    }
                    e.step = step;
                }
                e.error_m
            }
            None => {
                // First in view: the stationary distribution.
                let error_m = [draw(0), draw(1), draw(2)];
                self.errors.push(Error {
                    name: name.into(),
                    error_m,
                    step,
                });
                error_m
            }
        }
    }
}

impl Perception for SimulatedDetector {
    fn perceive(&mut self, step: u32, view: &CameraView) -> Percept {
        let (seed, c) = (self.seed, self.config);
        for track in &mut self.tracks {
            track.keypoint.visible = false;
        }
        for sighting in &view.in_view {
            let name = sighting.name.as_str();
            let noise = self.noise(name, step);
            if uniform(seed, name, Draw::Miss, step) < c.miss_rate {
                continue;
            }
            let mut p = sighting.position_m;
            for (axis, v) in p.iter_mut().enumerate() {
                *v += c.bias_m * normal(seed, name, Draw::Bias(axis), 0) + noise[axis];
            }
            let keypoint = Keypoint {
                name: sighting.name.clone(),
                position_m: p,
                visible: true,
                confidence: sighting
                    .confidence
                    .filter(|x| x.is_finite())
                    .map_or(c.visible_confidence, |x| x.clamp(0.0, 1.0)),
            };
            let track = Track {
                keypoint,
                last_seen_step: step,
                anchor_m: p,
            };
            match self.tracks.iter_mut().find(|t| t.keypoint.name == name) {
                Some(old) => *old = track,
                None => self.tracks.push(track),
            }
        }
        let half_life = f64::from(c.half_life_steps.max(1));
        for track in &mut self.tracks {
            if track.keypoint.visible {
                continue;
            }
            let name = track.keypoint.name.as_str();
            if uniform(seed, name, Draw::False, step) < c.false_sighting_rate {
                let angle = std::f64::consts::TAU * uniform(seed, name, Draw::FalseOffset(0), step);
                let [near, far] = FALSE_OFFSET_M;
                let r = near + (far - near) * uniform(seed, name, Draw::FalseOffset(1), step);
                let [x, y, z] = track.anchor_m;
                track.keypoint.position_m = [x + r * angle.cos(), y + r * angle.sin(), z];
                track.keypoint.visible = true;
                track.keypoint.confidence = c.visible_confidence;
                track.last_seen_step = step;
            } else {
                let age = f64::from(step.saturating_sub(track.last_seen_step));
                track.keypoint.confidence =
                    (f64::from(c.hidden_confidence) * 0.5f64.powf(age / half_life)) as f32;
            }
        }
        Percept {
            keypoints: self.tracks.iter().map(|t| t.keypoint.clone()).collect(),
            cue: view.text.clone(),
        }
    }
}

/// What a draw is for: each has its own stream per object.
#[derive(Debug, Clone, Copy)]
enum Draw {
    Bias(usize),
    Noise(usize),
    Miss,
    False,
    FalseOffset(usize),
}

impl Draw {
    fn tag(self) -> u64 {
        match self {
            Draw::Bias(axis) => axis as u64,
            Draw::Noise(axis) => 3 + axis as u64,
            Draw::Miss => 6,
            Draw::False => 7,
            Draw::FalseOffset(k) => 8 + k as u64,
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

/// A generator state from (seed, name, draw, step): repeatable, machine-independent.
fn state(seed: u64, name: &str, draw: Draw, step: u32) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    let mut s = seed ^ h.rotate_left(17);
    splitmix(&mut s) ^ (draw.tag() << 32 | u64::from(step))
}

fn unit(state: &mut u64) -> f64 {
    (splitmix(state) >> 11) as f64 / (1u64 << 53) as f64
}

/// A uniform draw in 0..1.
fn uniform(seed: u64, name: &str, draw: Draw, step: u32) -> f64 {
    unit(&mut state(seed, name, draw, step))
}

/// A standard normal draw (Box-Muller).
fn normal(seed: u64, name: &str, draw: Draw, step: u32) -> f64 {
    let mut s = state(seed, name, draw, step);
    let u1 = unit(&mut s) + 0.5 / (1u64 << 53) as f64;
    let u2 = unit(&mut s);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests;
