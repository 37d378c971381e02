//! Run headers of trace format 1, read into today's [`RunMeta`]; format 2's run header is
//! today's. Both formats carry a step's memories inline (format 3 refers to them by version).
//!
//! Format 1 recorded the loop's settings as an error model (`vlm`, whose numbers were NaN, written
//! as `null`, for a VLM that was not the simulated one) and the keypoint noise alone, without the
//! VLM's backend, the rest of the perception config or the judge. Its steps lack `truth_now` and
//! `oracle` (read as empty and none). What it did not record is read as what that version ran:
//! the detector's confidences at their defaults and its noise a fresh independent draw a step
//! without bias, missed or false detections, the vote as the program declared it, PACE as
//! the judge; a VLM whose model was not recorded is [`VlmProtocol::NotRecorded`].

use hymes_env::PerceptionConfig;
use serde::Deserialize;

use crate::oracle::StageJudge;
use crate::pace::PaceConfig;
use crate::protocol::{LoopSettings, SAFETY_ENVELOPE, VOTE, VlmProtocol};
use crate::record::{Identity, Mode, RunMeta};
use crate::vlm::VlmErrorModel;

/// The trace format whose run header this module reads.
pub(super) const FORMAT: &str = "1";
/// The format before memories were written once per change: today's run header, every step with
/// s_t and s_{t+1} inline.
pub(super) const FORMAT_2: &str = "2";

#[derive(Debug, Deserialize)]
struct RunMetaV1 {
    hymes_version: String,
    mode: Mode,
    policy: Identity,
    program: Option<Identity>,
    settings: SettingsV1,
}

#[derive(Debug, Deserialize)]
struct SettingsV1 {
    execute_steps: usize,
    lambda0: f64,
    beta: f64,
    p_mid: f64,
    pace: PaceConfig,
    vlm_every: u32,
    /// The simulated VLM's error model; `null` numbers for any other backend.
    vlm: serde_json::Value,
    keypoint_noise_m: f64,
}

/// A format-1 run header (its `json` entry) as today's [`RunMeta`].
pub(super) fn run_meta(json: &str) -> Result<RunMeta, serde_json::Error> {
    let old: RunMetaV1 = serde_json::from_str(json)?;
    let s = old.settings;
    let vlm = match serde_json::from_value::<VlmErrorModel>(s.vlm) {
        Ok(model) => VlmProtocol::Simulated { model },
        Err(_) => VlmProtocol::NotRecorded,
    };
    Ok(RunMeta {
        hymes_version: old.hymes_version,
        mode: old.mode,
        judge: StageJudge::Pace,
        policy: old.policy,
        program: old.program,
        settings: LoopSettings {
            perception: PerceptionConfig::independent_noise(s.keypoint_noise_m),
            // format 1 predates the physics variation
            physics: hymes_env::PhysicsVariation::Nominal,
            vlm,
            prompt: crate::config::Prompt::before_it_was_recorded(),
            stage_choice: crate::config::StageChoice::Memory,
            vlm_every: s.vlm_every,
            pace: s.pace,
            vote: VOTE.into(),
            execute_steps: s.execute_steps,
            guidance: [s.lambda0, s.beta, s.p_mid],
            safety_envelope: SAFETY_ENVELOPE.into(),
        },
    })
}
