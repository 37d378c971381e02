//! The composition root's seams: what a run is handed instead of building it. A front end (the
//! CLI's `run`, `bench`, `validate`, `robot`) composes a [`Backends`] and passes it in
//! [`RunSetup`](crate::RunSetup); the loop opens no policy, detector or VLM of its own.
//!
//! | seam | made | the standard one ([`Backends::standard`]) |
//! |---|---|---|
//! | [`PolicyFactory`] | one session per worker thread | [`PolicySource`]: a local ONNX folder, a `[remote]` folder or a velocity server's address (`hymes_remote::open_policy`) |
//! | [`PerceptionFactory`] | one tracker per episode, seeded | [`PerceptionConfig`]: the tracker every path uses ([`SimulatedDetector`]: seen once, last seen, the simulated detector's errors) |
//! | [`VlmFactory`] | one VLM per episode, seeded | [`VlmBackend`]: `simulated`, `none` or `openai:<url>` |

use hymes_env::{Perception, PerceptionConfig, SimulatedDetector};
use hymes_policy::{MotorPolicy, PolicySource, PolicySpec};

use crate::config::{LoopConfig, VlmBackend};
use crate::error::LoopError;
use crate::vlm::Vlm;

/// Opens policy sessions: each worker thread opens its own.
pub trait PolicyFactory: Sync {
    /// What the policy takes and returns, without a session where none is needed (the expert's
    /// runs read a local manifest only).
    fn spec(&self) -> Result<PolicySpec, LoopError>;
    /// A session of the policy.
    fn open(&self) -> Result<Box<dyn MotorPolicy>, LoopError>;
    /// What it opens, as the user named it (messages).
    fn describe(&self) -> String;
}

fn open_failed(e: hymes_remote::OpenError) -> LoopError {
    LoopError::Policy {
        policy: e.policy,
        message: e.message,
    }
}

impl PolicyFactory for PolicySource {
    fn spec(&self) -> Result<PolicySpec, LoopError> {
        hymes_remote::policy_spec(self).map_err(open_failed)
    }

    fn open(&self) -> Result<Box<dyn MotorPolicy>, LoopError> {
        hymes_remote::open_policy(self).map_err(open_failed)
    }

    fn describe(&self) -> String {
        self.to_string()
    }
}

/// Starts each episode's perception: what the program sees of the cameras' views.
pub trait PerceptionFactory: Sync {
    /// A fresh tracker for one episode with its own error stream `seed`.
    fn start(&self, seed: u64) -> Box<dyn Perception>;
}

impl PerceptionFactory for PerceptionConfig {
    fn start(&self, seed: u64) -> Box<dyn Perception> {
        Box::new(SimulatedDetector::new(*self, seed))
    }
}

/// What a VLM is shown when asked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct VlmShown {
    /// What a camera could see of the stage now (the scorer's `VlmTruth`): a simulated VLM's
    /// input, never the program's.
    pub camera_truth: bool,
    /// The environment's recent rendered frames (a real VLM's input).
    pub frames: bool,
}

/// Starts each episode's VLM.
pub trait VlmFactory: Sync {
    /// A fresh VLM for one episode (`seed`: its own stream), or None: no VLM.
    fn start(&self, seed: u64) -> Option<Box<dyn Vlm>>;
    /// What its questions carry.
    fn shown(&self) -> VlmShown;
}

impl VlmFactory for VlmBackend {
    fn start(&self, seed: u64) -> Option<Box<dyn Vlm>> {
        VlmBackend::start(self, seed)
    }

    fn shown(&self) -> VlmShown {
        match self {
            VlmBackend::Simulated(_) => VlmShown {
                camera_truth: true,
                frames: false,
            },
            VlmBackend::OpenAi(_) => VlmShown {
                camera_truth: false,
                frames: true,
            },
            VlmBackend::None => VlmShown::default(),
        }
    }
}

/// A run's backends, composed by its caller.
#[derive(Clone, Copy)]
pub struct Backends<'a> {
    pub policy: &'a dyn PolicyFactory,
    pub perception: &'a dyn PerceptionFactory,
    pub vlm: &'a dyn VlmFactory,
}

impl<'a> Backends<'a> {
    /// The standard composition: the policy `source` names, and the tracker and VLM `config`
    /// describes (what its recorded settings say ran).
    pub fn standard(source: &'a PolicySource, config: &'a LoopConfig) -> Backends<'a> {
        Backends {
            policy: source,
            perception: &config.perception,
            vlm: &config.vlm,
        }
    }
}

impl std::fmt::Debug for Backends<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Backends")
            .field("policy", &self.policy.describe())
            .finish_non_exhaustive()
    }
}
