//! A report's protocol (EVALUATION.md rule 6): everything that made its numbers, so that two
//! reports with different protocols are never compared by mistake.
//!
//! [`LoopSettings`] is the loop's share of it (perception, the VLM, PACE, guidance, execution):
//! every report's [`Protocol`] carries it flattened, and every trace's run header carries it as
//! its `settings`, so a trace says how it was made as a report does.

use hymes_env::{PerceptionConfig, PhysicsVariation};
use serde::{Deserialize, Serialize};

use crate::arm::Arm;
use crate::config::{Actor, LoopConfig, Prompt, StageChoice, VlmBackend};
use crate::oracle::StageJudge;
use crate::pace::PaceConfig;
use crate::vlm::VlmErrorModel;

/// Identity of the artifacts a run used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Identity {
    /// A display name (program crate or file name, policy name).
    pub name: String,
    /// sha256 of the bytes that ran (the component; the policy manifest's content digest).
    pub digest: String,
}

/// One task's share of a protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskProtocol {
    pub id: String,
    pub category: String,
    pub episodes: u32,
    /// Seeds `first..=last` (evaluation seeds start at 0, development seeds at 10000).
    pub seeds: [u64; 2],
    pub step_limit: u32,
    pub policy: Identity,
    /// The program of the steered arm (none for a baseline-only run).
    pub program: Option<Identity>,
}

/// Which VLM answered PACE's questions. An OpenAI-compatible server is named by its url and
/// model; its api key is never recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "backend", rename_all = "kebab-case")]
pub enum VlmProtocol {
    /// The simulator's scorer through what a camera could see, with this error model.
    Simulated {
        model: VlmErrorModel,
    },
    OpenAi {
        url: String,
        model: String,
    },
    None,
    /// Read from a trace of format 1 whose VLM was not the simulated one: that format recorded
    /// only the simulated VLM's error model, so which backend ran is not known.
    NotRecorded,
}

impl VlmProtocol {
    /// How `backend` is recorded.
    pub fn of(backend: &VlmBackend) -> VlmProtocol {
        match backend {
            VlmBackend::Simulated(m) => VlmProtocol::Simulated { model: *m },
            VlmBackend::OpenAi(c) => VlmProtocol::OpenAi {
                url: c.base_url.clone(),
                model: c.model.clone(),
            },
            VlmBackend::None => VlmProtocol::None,
        }
    }
}

/// How stage votes are sized: the program declares each stage's k and w.
pub const VOTE: &str = "per stage as the program declares it (SDK default k = 3 of w = 5)";
/// What the safety envelope is.
pub const SAFETY_ENVELOPE: &str =
    "the action space's envelope (SO-101: joint limits, step limits, table clearance)";

/// The loop's settings that shape every episode, as reports and trace headers record them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopSettings {
    /// The simulated detector: keypoint noise, confidences.
    pub perception: PerceptionConfig,
    /// The simulator's physical constants: nominal, or varied per episode. Reports and traces
    /// made before the variation existed ran at the nominal constants, and read so.
    #[serde(default = "nominal_physics")]
    pub physics: PhysicsVariation,
    pub vlm: VlmProtocol,
    /// The policy's prompt: `task` (the task instruction throughout, the paper's protocol) or
    /// `stage` (the active stage's sub-instruction). Runs recorded before it was a setting gave
    /// the stage's words.
    #[serde(default = "Prompt::before_it_was_recorded")]
    pub prompt: Prompt,
    /// Where the active stage came from: `memory` (the program's) or `memoryless` (the
    /// hierarchical arm's chooser).
    #[serde(default)]
    pub stage_choice: StageChoice,
    /// A VLM question every this many control steps while a stage has one.
    pub vlm_every: u32,
    /// PACE's query period and evidence sources.
    pub pace: PaceConfig,
    /// The k-of-w vote: each stage declares its own; the SDK's default is k = 3, w = 5.
    pub vote: String,
    /// Environment steps executed from each sampled chunk before re-planning.
    pub execute_steps: usize,
    /// Eq. 9's schedule of the guidance scale: lambda_0, beta, p_mid.
    pub guidance: [f64; 3],
    pub safety_envelope: String,
}

fn nominal_physics() -> PhysicsVariation {
    PhysicsVariation::Nominal
}

impl LoopConfig {
    /// The settings reports and trace headers record.
    pub fn settings(&self) -> LoopSettings {
        LoopSettings::of(self)
    }
}

impl LoopSettings {
    /// The settings of `config`.
    pub fn of(config: &LoopConfig) -> LoopSettings {
        LoopSettings {
            perception: config.perception,
            physics: config.physics,
            vlm: VlmProtocol::of(&config.vlm),
            prompt: config.prompt,
            stage_choice: config.stage_choice,
            vlm_every: config.vlm_every,
            pace: config.pace.clone(),
            vote: VOTE.into(),
            execute_steps: config.execute_steps,
            guidance: [
                config.schedule.lambda0,
                config.schedule.beta,
                config.schedule.p_mid,
            ],
            safety_envelope: SAFETY_ENVELOPE.into(),
        }
    }
}

/// One arm a report compares.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmProtocol {
    pub arm: Arm,
    /// Who decided the program's stage events; None when no program ran.
    pub stage_events: Option<StageJudge>,
    /// What the policy was told (reports written before this was recorded: the stage's words).
    #[serde(default = "Prompt::before_it_was_recorded")]
    pub prompt: Prompt,
    /// Where the active stage came from; None when no program ran.
    #[serde(default)]
    pub stage_choice: Option<StageChoice>,
    pub description: String,
}

impl ArmProtocol {
    pub fn of(arm: Arm) -> ArmProtocol {
        ArmProtocol {
            arm,
            stage_events: (arm != Arm::Baseline).then(|| arm.judge()),
            prompt: arm.prompt(),
            stage_choice: (arm != Arm::Baseline).then(|| arm.stage_choice()),
            description: arm.description().into(),
        }
    }
}

/// How a report's numbers were made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Protocol {
    pub hymes_version: String,
    /// Who moved the arm: `policy` or `expert` (a program test, not a policy score).
    pub actor: String,
    /// The arms the report's numbers come from, in table order.
    pub arms: Vec<ArmProtocol>,
    pub tasks: Vec<TaskProtocol>,
    pub episodes: u32,
    /// What ends an episode, for every arm alike.
    pub episode_end: String,
    pub tsr: String,
    pub csr: String,
    #[serde(flatten)]
    pub settings: LoopSettings,
}

impl Protocol {
    /// The protocol of a run of `tasks` under `config`: one steered arm, judged as `config`
    /// says ([`Protocol::with_arms`] names others).
    pub fn new(config: &LoopConfig, actor: Actor, tasks: Vec<TaskProtocol>) -> Protocol {
        Protocol {
            hymes_version: env!("CARGO_PKG_VERSION").into(),
            actor: match actor {
                Actor::Policy => "policy",
                Actor::Expert => "expert",
            }
            .into(),
            arms: vec![ArmProtocol::of(Arm::of_config(
                crate::arm::Mode::Hymes,
                config,
            ))],
            episodes: tasks.iter().map(|t| t.episodes).sum(),
            tasks,
            episode_end: "the task's goal predicate holds, the step limit, the program's own claim that its plan is done, or a program failure".into(),
            tsr: "share of episodes whose goal predicate holds at the end".into(),
            csr: "ordered stages completed / stages, averaged over episodes".into(),
            settings: LoopSettings::of(config),
        }
    }

    /// The same protocol for these arms (in the order given).
    pub fn with_arms(mut self, arms: &[Arm]) -> Protocol {
        self.arms = arms.iter().copied().map(ArmProtocol::of).collect();
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_protocol_keeps_its_json_keys_and_names_its_arms() {
        let p = Protocol::new(&LoopConfig::default(), Actor::Policy, vec![])
            .with_arms(&[Arm::Baseline, Arm::Oracle]);
        let json = serde_json::to_value(&p).expect("json");
        for key in [
            "perception",
            "physics",
            "vlm",
            "vlm_every",
            "pace",
            "vote",
            "execute_steps",
            "guidance",
            "safety_envelope",
            "arms",
        ] {
            assert!(json.get(key).is_some(), "{key}");
        }
        assert_eq!(json["vlm"]["backend"], "simulated");
        assert_eq!(json["arms"][0]["arm"], "baseline");
        assert!(json["arms"][0]["stage_events"].is_null());
        assert_eq!(json["arms"][1]["stage_events"], "oracle");
        assert_eq!(json["physics"], "varied");
        let back: Protocol = serde_json::from_value(json.clone()).expect("reads back");
        assert_eq!(back, p);
        // a report from before the variation ran at the nominal constants
        let mut old = json;
        old.as_object_mut().expect("an object").remove("physics");
        let old: Protocol = serde_json::from_value(old).expect("an old report reads");
        assert_eq!(old.settings.physics, PhysicsVariation::Nominal);
    }

    #[test]
    fn an_openai_vlm_is_recorded_by_url_and_model_only() {
        let config = LoopConfig {
            vlm: VlmBackend::OpenAi(crate::openai::OpenAiConfig {
                base_url: "http://127.0.0.1:8080/v1".into(),
                model: "qwen".into(),
                api_key: Some("secret-key".into()),
                ..crate::openai::OpenAiConfig::default()
            }),
            ..LoopConfig::default()
        };
        let text = serde_json::to_string(&LoopSettings::of(&config)).expect("json");
        assert!(text.contains("open-ai") && text.contains("qwen"), "{text}");
        assert!(!text.contains("secret-key"), "{text}");
    }
}
