//! A report's protocol (EVALUATION.md rule 6): everything that made its numbers, so that two
//! reports with different protocols are never compared by mistake.

use hymes_env::PerceptionConfig;
use serde::Serialize;

use crate::config::{Actor, LoopConfig, VlmBackend};
use crate::record::Identity;
use crate::{PaceConfig, VlmErrorModel};

/// One task's share of a protocol.
#[derive(Debug, Clone, PartialEq, Serialize)]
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

/// Which VLM answered PACE's questions.
#[derive(Debug, Clone, PartialEq, Serialize)]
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
}

/// How a report's numbers were made.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Protocol {
    pub hymes_version: String,
    /// Who moved the arm: `policy` or `expert` (a program test, not a policy score).
    pub actor: String,
    pub tasks: Vec<TaskProtocol>,
    pub episodes: u32,
    /// What ends an episode, for every arm alike.
    pub episode_end: &'static str,
    pub tsr: &'static str,
    pub csr: &'static str,
    pub perception: PerceptionConfig,
    pub vlm: VlmProtocol,
    /// A VLM question every this many control steps while a stage has one.
    pub vlm_every: u32,
    pub pace: PaceConfig,
    /// The k-of-w vote: each stage declares its own; the SDK's default is k = 3, w = 5.
    pub vote: &'static str,
    /// Environment steps executed from each sampled chunk before re-planning.
    pub execute_steps: usize,
    /// Eq. 9's schedule of the guidance scale.
    pub guidance: [f64; 3],
    pub safety_envelope: &'static str,
}

impl Protocol {
    /// The protocol of a run of `tasks` under `config`.
    pub fn new(config: &LoopConfig, actor: Actor, tasks: Vec<TaskProtocol>) -> Protocol {
        Protocol {
            hymes_version: env!("CARGO_PKG_VERSION").into(),
            actor: match actor {
                Actor::Policy => "policy",
                Actor::Expert => "expert",
            }
            .into(),
            episodes: tasks.iter().map(|t| t.episodes).sum(),
            tasks,
            episode_end: "the task's goal predicate holds, the step limit, the program's own claim that its plan is done, or a program failure",
            tsr: "share of episodes whose goal predicate holds at the end",
            csr: "ordered stages completed / stages, averaged over episodes",
            perception: config.perception,
            vlm: match &config.vlm {
                VlmBackend::Simulated(m) => VlmProtocol::Simulated { model: *m },
                VlmBackend::OpenAi(c) => VlmProtocol::OpenAi {
                    url: c.base_url.clone(),
                    model: c.model.clone(),
                },
                VlmBackend::None => VlmProtocol::None,
            },
            vlm_every: config.vlm_every,
            pace: config.pace.clone(),
            vote: "per stage as the program declares it (SDK default k = 3 of w = 5)",
            execute_steps: config.execute_steps,
            guidance: [
                config.schedule.lambda0,
                config.schedule.beta,
                config.schedule.p_mid,
            ],
            safety_envelope: "the action space's envelope (SO-101: joint limits, step limits, table clearance)",
        }
    }
}
