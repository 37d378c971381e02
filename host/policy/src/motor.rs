//! The policy seam of the loop: a motor policy the loop can condition on an observation and then
//! integrate, guided or not. The local ONNX [`Policy`] is one; a remote velocity server
//! (`hymes-remote`, VELOCITY_PROTOCOL.md) is another.
//!
//! Per control step the loop calls [`MotorPolicy::condition`] once with one observation a row
//! (each row what [`PolicySpec::needs`] asks for: the flat observation vector, the state, the
//! camera frames, the instruction), gets the context rows back, and then hands the policy to
//! [`GuidedSampler`](crate::GuidedSampler) as a [`VelocityField`]: one batched call per Euler
//! step, the constraint's gradient added between them.

use std::path::PathBuf;

use crate::adapter::GripperChannel;
use crate::field::{FieldError, TimeConvention, VelocityField};
use crate::normalization::Normalization;
use crate::policy::{ActionSpace, Policy};

/// An RGB frame, 8 bits a channel, row-major, no padding.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbFrame {
    pub width: u32,
    pub height: u32,
    /// `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

impl RgbFrame {
    /// This frame at `width` x `height`, nearest pixel (a copy when the size is already right).
    pub fn resized(&self, width: u32, height: u32) -> RgbFrame {
        if (self.width, self.height) == (width, height) {
            return self.clone();
        }
        let (sw, sh) = (self.width.max(1) as usize, self.height.max(1) as usize);
        let mut rgb = Vec::with_capacity(width as usize * height as usize * 3);
        for v in 0..height as usize {
            let sv = (v * sh / height.max(1) as usize).min(sh - 1);
            for u in 0..width as usize {
                let su = (u * sw / width.max(1) as usize).min(sw - 1);
                let at = (sv * sw + su) * 3;
                rgb.extend_from_slice(self.rgb.get(at..at + 3).unwrap_or(&[0, 0, 0]));
            }
        }
        RgbFrame { width, height, rgb }
    }
}

/// A camera a policy reads, by the name it knows it by.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraNeed {
    pub name: String,
    pub width: u32,
    pub height: u32,
}

/// What a policy reads from each observation.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Needs {
    /// The environment's flat observation vector of this many numbers (a local policy's
    /// `observation.dim`).
    pub vector: Option<usize>,
    /// The robot's state (the row of the action space that holds the arm), this many numbers.
    pub state: Option<usize>,
    /// Camera frames, in this order.
    pub cameras: Vec<CameraNeed>,
}

/// The shape of a policy's chunks and how it is integrated.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicySpec {
    /// Chunk steps H.
    pub horizon: usize,
    /// The real action dimensions D: the first D columns of each chunk row.
    pub action_dim: usize,
    /// Columns the field integrates (>= `action_dim`; LeRobot pads to 32).
    pub field_dim: usize,
    /// Euler steps N.
    pub steps: usize,
    pub convention: TimeConvention,
    /// The model-space map over all `field_dim` columns (padding columns: identity).
    pub normalization: Normalization,
    pub space: ActionSpace,
    /// Metres per action unit of an `ee-delta` space's position columns (a local manifest's
    /// `[actions] delta_scale_m`, 0.01 when it gives none; a velocity server's metadata
    /// `delta_scale_m`, None when it sends none).
    pub delta_scale_m: Option<f64>,
    /// Which action column is the gripper and which values mean closed and open (a manifest's
    /// `[actions.gripper]`, a server's metadata `gripper`), when the policy has one.
    pub gripper: Option<GripperChannel>,
    pub needs: Needs,
    /// Every call must have the loop's full batch of rows (ONNX Runtime picks kernels by batch
    /// size, so a varying batch would make an episode depend on its neighbours); otherwise one
    /// row per live episode.
    pub fixed_batch: bool,
}

impl PolicySpec {
    /// The first `action_dim` columns of each of the `horizon` rows of a `field_dim`-wide chunk.
    pub fn actions_of(&self, chunk: &[f64]) -> Vec<f64> {
        if self.field_dim == self.action_dim {
            return chunk.to_vec();
        }
        chunk
            .chunks(self.field_dim.max(1))
            .flat_map(|row| row.iter().take(self.action_dim).copied())
            .collect()
    }

    /// An action row widened to `field_dim` columns (padding zeros).
    pub fn widen(&self, row: &[f64]) -> Vec<f64> {
        let mut out = row.to_vec();
        out.resize(self.field_dim, 0.0);
        out
    }
}

/// One row's observation, as [`PolicySpec::needs`] asked for it (what it did not ask for may be
/// empty).
#[derive(Debug, Clone, Copy)]
pub struct PolicyObservation<'a> {
    pub vector: &'a [f32],
    pub state: &'a [f64],
    pub frames: &'a [RgbFrame],
    /// The instruction the policy is given now (the task's, or the active stage's).
    pub instruction: &'a str,
}

impl PolicyObservation<'static> {
    /// A row with nothing in it (an idle row of a fixed batch).
    pub const EMPTY: PolicyObservation<'static> = PolicyObservation {
        vector: &[],
        state: &[],
        frames: &[],
        instruction: "",
    };
}

/// A policy the loop samples from: conditioned once a control step, then integrated as a field.
pub trait MotorPolicy: VelocityField + Send {
    fn spec(&self) -> &PolicySpec;

    /// Conditions the field on one observation a row and returns the context rows
    /// (`rows.len()` x [`context_dim`](VelocityField::context_dim)); the velocity calls that
    /// follow use them. A remote policy sends its prefix here.
    fn condition(&mut self, rows: &[PolicyObservation<'_>]) -> Result<Vec<f32>, FieldError>;

    /// The model's own integration of `noise` from the last conditioning, unsteered, when the
    /// policy can give it (a remote server's `sample`): the reference hymes's integration is
    /// checked against.
    fn reference_sample(&mut self, noise: &[f32]) -> Option<Result<Vec<f32>, FieldError>> {
        let _ = noise;
        None
    }

    /// The most rows one call may hold, when the policy has a limit (a server's `max_batch`).
    fn max_batch(&self) -> Option<usize> {
        None
    }
}

impl MotorPolicy for LocalPolicy {
    fn spec(&self) -> &PolicySpec {
        &self.spec
    }

    fn condition(&mut self, rows: &[PolicyObservation<'_>]) -> Result<Vec<f32>, FieldError> {
        let dim = self.policy.manifest.observation.dim;
        let mut obs = vec![0.0f64; rows.len() * dim];
        for (r, row) in rows.iter().enumerate() {
            // An idle row stays zeros; a live one must be the manifest's size.
            if row.vector.is_empty() && row.instruction.is_empty() {
                continue;
            }
            if row.vector.len() != dim {
                return Err(FieldError::Shape {
                    what: "observation",
                    expected: dim,
                    got: row.vector.len(),
                });
            }
            for (o, v) in obs[r * dim..(r + 1) * dim].iter_mut().zip(row.vector) {
                *o = f64::from(*v);
            }
        }
        let instructions: Vec<&str> = rows.iter().map(|r| r.instruction).collect();
        self.policy
            .encode_instructed(&obs, &instructions)
            .map_err(|e| FieldError::Backend(e.to_string()))
    }
}

/// A local policy folder (ONNX graphs) as a [`MotorPolicy`].
#[derive(Debug)]
pub struct LocalPolicy {
    pub policy: Policy,
    spec: PolicySpec,
}

impl LocalPolicy {
    pub fn new(policy: Policy) -> Self {
        let spec = Self::spec_of(&policy.manifest);
        Self { policy, spec }
    }

    /// The spec of a local policy folder's manifest.
    pub fn spec_of(m: &crate::Manifest) -> PolicySpec {
        PolicySpec {
            horizon: m.actions.horizon,
            action_dim: m.actions.dim,
            field_dim: m.actions.dim,
            steps: m.sampling.steps,
            convention: m.sampling.time_convention,
            normalization: m.action_normalization(),
            space: m.actions.space,
            delta_scale_m: match m.actions.space {
                ActionSpace::EeDelta => Some(m.actions.delta_scale_m.unwrap_or(0.01)),
                _ => m.actions.delta_scale_m,
            },
            gripper: m.actions.gripper.map(|g| GripperChannel {
                index: g.index,
                closed: g.closed,
                open: g.open,
            }),
            needs: Needs {
                vector: Some(m.observation.dim),
                state: None,
                cameras: vec![],
            },
            fixed_batch: true,
        }
    }
}

impl VelocityField for LocalPolicy {
    fn horizon(&self) -> usize {
        self.policy.horizon()
    }
    fn action_dim(&self) -> usize {
        self.policy.action_dim()
    }
    fn context_dim(&self) -> usize {
        self.policy.context_dim()
    }
    fn velocity(
        &mut self,
        x: &[f32],
        time: &[f32],
        context: &[f32],
        out: &mut [f32],
    ) -> Result<(), FieldError> {
        self.policy.velocity(x, time, context, out)
    }
}

/// Where a policy comes from: `--policy` as a user gives it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PolicySource {
    /// A policy folder: local graphs, or a `[remote]` manifest naming a server.
    Folder(PathBuf),
    /// A velocity server's address (`ws://host:port`).
    Url(String),
}

impl PolicySource {
    /// `ws://...` or `wss://...` is a server; anything else a folder.
    pub fn parse(arg: &str) -> Self {
        if arg.starts_with("ws://") || arg.starts_with("wss://") {
            Self::Url(arg.to_string())
        } else {
            Self::Folder(PathBuf::from(arg))
        }
    }
}

impl std::fmt::Display for PolicySource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Folder(p) => write!(f, "{}", p.display()),
            Self::Url(u) => f.write_str(u),
        }
    }
}

impl From<PathBuf> for PolicySource {
    fn from(p: PathBuf) -> Self {
        Self::Folder(p)
    }
}

impl From<&std::path::Path> for PolicySource {
    fn from(p: &std::path::Path) -> Self {
        Self::Folder(p.to_path_buf())
    }
}

/// A remote policy folder's `policy.toml` (POLICY_FORMAT.md, "A remote policy"): no graphs, the
/// address of a velocity server (VELOCITY_PROTOCOL.md) and how long to wait for it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteManifest {
    pub format: String,
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub remote: RemoteSection,
}

/// `[remote]`.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteSection {
    /// `ws://host:port`.
    pub url: String,
    /// One request's reply, milliseconds.
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: u64,
    /// The connection, its handshake and the metadata frame, milliseconds.
    #[serde(default = "default_timeout_ms")]
    pub connect_timeout_ms: u64,
    /// When given, the server's `action_space` must be this one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub space: Option<ActionSpace>,
}

fn default_timeout_ms() -> u64 {
    10_000
}

/// The longest timeout a remote manifest may ask for (ten minutes).
pub const MAX_TIMEOUT_MS: u64 = 600_000;

impl RemoteManifest {
    /// The remote manifest in `dir/policy.toml`, or `None` when the folder is a local policy
    /// (no `[remote]` table).
    pub fn load(dir: &std::path::Path) -> Result<Option<Self>, crate::ManifestError> {
        use crate::ManifestError;
        let path = dir.join(crate::policy::MANIFEST_FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| ManifestError::Io {
            path: path.clone(),
            source,
        })?;
        let parse = |message: String| ManifestError::Parse {
            path: path.clone(),
            message,
        };
        let table: toml::Table = toml::from_str(&text).map_err(|e| parse(e.to_string()))?;
        if !table.contains_key("remote") {
            return Ok(None);
        }
        let m: Self = toml::from_str(&text).map_err(|e| parse(e.to_string()))?;
        if m.format != crate::policy::FORMAT {
            return Err(ManifestError::Format {
                path,
                found: m.format,
            });
        }
        let invalid = |field: &str, reason: String| ManifestError::Invalid {
            path: path.clone(),
            field: field.into(),
            reason,
        };
        if !(m.remote.url.starts_with("ws://") || m.remote.url.starts_with("wss://")) {
            return Err(invalid(
                "remote.url",
                format!("{:?} is not a ws:// address", m.remote.url),
            ));
        }
        for (field, ms) in [
            ("remote.timeout_ms", m.remote.timeout_ms),
            ("remote.connect_timeout_ms", m.remote.connect_timeout_ms),
        ] {
            if ms == 0 || ms > MAX_TIMEOUT_MS {
                return Err(invalid(
                    field,
                    format!("{ms} is out of 1..={MAX_TIMEOUT_MS}"),
                ));
            }
        }
        Ok(Some(m))
    }
}
