//! The flags that add a simulated detector's errors on top of a real detector's keypoints
//! (`hymes robot`'s keypoint socket, `hymes serve`'s `hymes/keypoints`): none by default, since a
//! real detector errs on its own; a client reporting a simulator's true positions wants them.

use anyhow::{Result, bail};

#[derive(Debug, Clone, clap::Args)]
pub struct ExtraDetectorErrors {
    /// Error added to the detector's keypoints, metres: a per-episode, per-object bias and a
    /// time-correlated noise of this standard deviation per axis (0 by default: a real detector
    /// has its own; a simulator's true positions want the simulated detector's 0.005).
    #[arg(long, default_value_t = 0.0)]
    pub keypoint_noise: f64,
    /// Extra missed detections: share of in-view keypoints a step dropped (0..1; default 0, a
    /// real detector misses on its own).
    #[arg(long, default_value_t = 0.0, value_parser = crate::run_cmd::parse_rate,
          allow_hyphen_values = true)]
    pub detection_miss_rate: f64,
    /// Extra false sightings: share of steps a tracked keypoint out of view is reported visible at
    /// a wrong position (0..1; default 0).
    #[arg(long, default_value_t = 0.0, value_parser = crate::run_cmd::parse_rate,
          allow_hyphen_values = true)]
    pub false_sighting_rate: f64,
}

impl ExtraDetectorErrors {
    /// The tracker's settings these flags ask for.
    pub fn config(&self) -> Result<hymes_env::PerceptionConfig> {
        if !(self.keypoint_noise.is_finite() && (0.0..1.0).contains(&self.keypoint_noise)) {
            bail!(
                "--keypoint-noise {} is not a noise level in metres",
                self.keypoint_noise
            );
        }
        Ok(hymes_env::PerceptionConfig {
            miss_rate: self.detection_miss_rate,
            false_sighting_rate: self.false_sighting_rate,
            ..hymes_env::PerceptionConfig::with_noise(self.keypoint_noise)
        })
    }
}
