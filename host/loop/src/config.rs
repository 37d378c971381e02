//! What shapes a run besides its jobs: who moves the arm, the VLM, guidance, PACE, perception,
//! who decides stage events.

use hymes_env::{PerceptionConfig, PhysicsVariation};
use hymes_policy::{AdaptiveSchedule, GuidanceOptions};
use hymes_runtime::types::Memory;

use crate::openai::OpenAiConfig;
use crate::oracle::StageJudge;
use crate::pace::PaceConfig;
use crate::vlm::VlmErrorModel;

/// Who moves the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Actor {
    /// The flow-matching policy, steered by the program's constraint in [`Mode::Hymes`](crate::arm::Mode).
    Policy,
    /// The simulator's scripted expert (the program still selects, verifies and updates, unapplied):
    /// for testing programs against a competent arm.
    Expert,
}

/// The words the policy is given at each control step (EVALUATION.md rule 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Prompt {
    /// The task instruction at every step, in every arm: the paper's v(a | o_t, l) with l fixed.
    /// The program steers through guidance alone.
    #[default]
    Task,
    /// The active stage's sub-instruction where the program gives a non-empty one, else the
    /// task instruction: a program that commands the policy at subtask granularity (the
    /// `hymes-prompted` and `hierarchical` arms), another method than the paper's.
    Stage,
}

impl Prompt {
    /// What runs recorded before the prompt was a setting did: the stage's words.
    pub fn before_it_was_recorded() -> Prompt {
        Prompt::Stage
    }

    /// The words the policy gets under this prompt: `task` (the task instruction) under
    /// [`Prompt::Task`]; under [`Prompt::Stage`] the active stage's sub-instruction of `memory`
    /// when it has a non-empty one, else `task` (no memory, a finished plan, a stage without
    /// words). The one rule the episode loop and a served session both follow.
    pub fn words<'a>(self, memory: Option<&'a Memory>, task: &'a str) -> &'a str {
        if self == Prompt::Task {
            return task;
        }
        memory
            .and_then(|m| m.plan.get(m.active as usize))
            .map(|stage| stage.instruction.trim())
            .filter(|text| !text.is_empty())
            .unwrap_or(task)
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Prompt::Task => "task",
            Prompt::Stage => "stage",
        }
    }
}

impl std::fmt::Display for Prompt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Prompt {
    type Err = String;

    fn from_str(text: &str) -> Result<Prompt, String> {
        match text.trim() {
            "task" => Ok(Prompt::Task),
            "stage" => Ok(Prompt::Stage),
            other => Err(format!(
                "unknown prompt {other:?}: expected task (the task instruction throughout) or \
                 stage (the active stage's sub-instruction)"
            )),
        }
    }
}

/// Where the active stage comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StageChoice {
    /// The program's memory s_t, advanced by the stage switch (verify -> vote -> update).
    #[default]
    Memory,
    /// No memory (the `hierarchical` arm): at every control step the program starts from `init`
    /// on that step's observation and advances through its plan while the scene shows progress:
    /// past a stage whose own check holds on that step's evidence (proprioception and
    /// perception; no VLM, no vote) and past one whose next stage's check holds (a pick whose
    /// place is done), so it picks the first stage not visibly done now. Nothing of the
    /// program's history, counters or latches survives a step.
    Memoryless,
}

/// Where VLM verdicts come from.
#[derive(Debug, Clone, PartialEq)]
pub enum VlmBackend {
    /// The simulator's scorer, through what a camera could see and an error model.
    Simulated(VlmErrorModel),
    /// An OpenAI-compatible chat-completions server (frames are rendered for it).
    OpenAi(OpenAiConfig),
    /// No VLM: PACE runs without visual evidence.
    None,
}

/// Everything that shapes a run besides the jobs.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopConfig {
    /// Environment steps executed from each sampled chunk.
    pub execute_steps: usize,
    /// Eq. 9's schedule of the guidance scale.
    pub schedule: AdaptiveSchedule,
    pub options: GuidanceOptions,
    pub pace: PaceConfig,
    /// Who decides the program's stage events: PACE (the HyMeS arm) or the scorer's truth (the
    /// oracle-memory arm, [`crate::oracle`]).
    pub judge: StageJudge,
    /// The policy's prompt: the task instruction (the paper's protocol) or the stage's words.
    pub prompt: Prompt,
    /// Where the active stage comes from: the program's memory, or chosen afresh every step.
    pub stage_choice: StageChoice,
    /// A VLM question every this many control steps while the stage has one.
    pub vlm_every: u32,
    pub vlm: VlmBackend,
    /// The simulated detector: keypoint noise (5 mm by default), confidences.
    pub perception: PerceptionConfig,
    /// Whether the simulator varies its physical constants per episode (varied by default;
    /// EVALUATION.md rule 1). The loop records it; whoever builds the simulator applies it.
    pub physics: PhysicsVariation,
    /// Episodes sampled together on one worker.
    pub batch: usize,
    /// Worker threads; 0 = one per core.
    pub workers: usize,
    /// Keep every step record (for a trace); otherwise only outcomes are kept.
    pub record_steps: bool,
    /// Render a PNG frame into the step record every this many control steps (when recording).
    pub frame_every: Option<u32>,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            execute_steps: 4,
            // Chosen on development seeds with the single arena policy (scripts/sweep-guidance,
            // seeds 10000.. and 20000..; BENCHMARKS.md): full strength at stage entry, halved at
            // 70 % of the residual removed. p_mid 0.4 (the earlier choice) and lambda_0 0 both
            // scored lower on both blocks.
            schedule: AdaptiveSchedule {
                lambda0: 700.0,
                beta: 15.0,
                p_mid: 0.7,
            },
            options: GuidanceOptions::default(),
            pace: PaceConfig::default(),
            judge: StageJudge::Pace,
            prompt: Prompt::Task,
            stage_choice: StageChoice::Memory,
            vlm_every: 2,
            vlm: VlmBackend::Simulated(VlmErrorModel::default()),
            perception: PerceptionConfig::default(),
            physics: PhysicsVariation::Varied,
            batch: 8,
            workers: 0,
            record_steps: false,
            frame_every: None,
        }
    }
}
