//! # hymes-remote: a motor policy in another process
//!
//! A flow-matching VLA (LeRobot's pi0, pi0.5, SmolVLA) stays in PyTorch, usually on a GPU, and
//! answers the hymes velocity protocol (host/policy/VELOCITY_PROTOCOL.md): the observation once
//! per control step (the prefix), then v(x_t, t) at each Euler step. hymes integrates and adds the
//! constraint's gradient between the steps, exactly as it does for a local ONNX policy, because
//! [`RemotePolicy`] is a [`MotorPolicy`] like [`hymes_policy::LocalPolicy`].
//!
//! - [`codec`]: msgpack messages in openpi's numpy convention;
//! - [`client`]: one connection, its metadata, one call at a time with a timeout;
//! - [`RemotePolicy`]: the loop's seam over a connection, reconnecting after a failure;
//! - [`open_policy`]: what a `--policy` argument names (an address, a `[remote]` folder, a local
//!   ONNX folder), opened: the one opener every front end uses;
//! - [`totals`]: what this process's calls cost, the server's own model time beside the round
//!   trip (`hymes run` reports the host's added cost from them);
//! - [`toy`]: a velocity server in Rust with a known field and injectable faults, for tests.
//!
//! A failure of the server (unreachable, closed mid-episode, a timeout, an `error` reply, a reply
//! that is malformed, of the wrong shape or not finite) comes back as
//! [`FieldError::Remote`]: the loop ends the episodes it served as `policy-server` failures,
//! holds the arm, and the next call reconnects.

pub mod client;
pub mod codec;
mod open;
pub mod totals;
pub mod toy;

pub use client::{Connection, Metadata, PrefixRequest, Prompt, RemoteError, Timeouts};
pub use open::{OpenError, open_policy, policy_spec};

use hymes_policy::motor::{MotorPolicy, Needs, PolicyObservation, PolicySpec, RemoteManifest};
use hymes_policy::policy::ActionSpace;
use hymes_policy::{FieldError, Normalization, VelocityField};

use codec::Array;

/// A velocity server as the loop's motor policy.
#[derive(Debug)]
pub struct RemotePolicy {
    url: String,
    timeouts: Timeouts,
    connection: Option<Connection>,
    metadata: Metadata,
    spec: PolicySpec,
    /// The live prefix and its batch.
    prefix: Option<(u64, usize)>,
}

impl RemotePolicy {
    /// Connects to `url` and reads what the server serves.
    pub fn open(url: &str, timeouts: Timeouts) -> Result<Self, RemoteError> {
        let connection = Connection::connect(url, timeouts)?;
        let metadata = connection.metadata.clone();
        let spec = spec_of(&metadata)?;
        Ok(Self {
            url: url.to_string(),
            timeouts,
            connection: Some(connection),
            metadata,
            spec,
            prefix: None,
        })
    }

    /// From a remote policy folder's manifest; its `space`, when given, must be the server's.
    pub fn from_manifest(m: &RemoteManifest) -> Result<Self, RemoteError> {
        let timeouts = Timeouts {
            connect: std::time::Duration::from_millis(m.remote.connect_timeout_ms),
            request: std::time::Duration::from_millis(m.remote.timeout_ms),
        };
        let policy = Self::open(&m.remote.url, timeouts)?;
        if let Some(space) = m.remote.space
            && space != policy.spec.space
        {
            return Err(RemoteError::Metadata(format!(
                "the server serves {:?}, the policy folder expects {space:?}",
                policy.spec.space
            )));
        }
        Ok(policy)
    }

    pub fn url(&self) -> &str {
        &self.url
    }

    pub fn metadata(&self) -> &Metadata {
        &self.metadata
    }

    /// The connection, reconnecting when the last one failed; the server must serve what it
    /// served before.
    fn connection(&mut self) -> Result<&mut Connection, RemoteError> {
        if self.connection.is_none() {
            let c = Connection::connect(&self.url, self.timeouts)?;
            if c.metadata != self.metadata {
                return Err(RemoteError::Metadata(
                    "the server's metadata changed since the policy was opened".into(),
                ));
            }
            self.connection = Some(c);
        }
        self.connection
            .as_mut()
            .ok_or_else(|| RemoteError::Transport("no connection".into()))
    }

    /// A failed call: the connection is dropped (the next call reconnects).
    fn failed(&mut self, e: RemoteError) -> FieldError {
        self.connection = None;
        self.prefix = None;
        FieldError::Remote(e.to_string())
    }

    fn live_prefix(&self, batch: usize) -> Result<u64, FieldError> {
        match self.prefix {
            Some((id, b)) if b == batch => Ok(id),
            Some((_, b)) => Err(FieldError::Shape {
                what: "batch (the prefix's)",
                expected: b,
                got: batch,
            }),
            None => Err(FieldError::Backend(
                "velocity asked before the policy was conditioned".into(),
            )),
        }
    }

    fn prefix_request(&self, rows: &[PolicyObservation<'_>]) -> Result<PrefixRequest, FieldError> {
        let m = &self.metadata;
        let batch = rows.len();
        if batch > m.max_batch {
            return Err(FieldError::Remote(format!(
                "{batch} episodes in one call, the server takes at most {} (run with --batch {})",
                m.max_batch, m.max_batch
            )));
        }
        let mut images = Vec::with_capacity(m.images.len());
        for (c, need) in m.images.iter().enumerate() {
            let (w, h) = (need.width as usize, need.height as usize);
            let mut bytes = Vec::with_capacity(batch * w * h * 3);
            for row in rows {
                let frame = row.frames.get(c).ok_or(FieldError::Shape {
                    what: "camera frames",
                    expected: m.images.len(),
                    got: row.frames.len(),
                })?;
                if (frame.width as usize, frame.height as usize) != (w, h)
                    || frame.rgb.len() != w * h * 3
                {
                    return Err(FieldError::Shape {
                        what: "camera frame bytes",
                        expected: w * h * 3,
                        got: frame.rgb.len(),
                    });
                }
                bytes.extend_from_slice(&frame.rgb);
            }
            images.push((need.name.clone(), Array::u8(vec![batch, h, w, 3], bytes)));
        }
        let mut state = Vec::with_capacity(batch * m.state_dim);
        if m.state_dim > 0 {
            for row in rows {
                if row.state.len() != m.state_dim {
                    return Err(FieldError::Shape {
                        what: "state",
                        expected: m.state_dim,
                        got: row.state.len(),
                    });
                }
                state.extend(row.state.iter().map(|&v| v as f32));
            }
        }
        Ok(PrefixRequest {
            batch,
            images,
            state,
            prompts: rows.iter().map(|r| r.instruction.to_string()).collect(),
        })
    }
}

/// The loop's spec of what a server serves.
fn spec_of(m: &Metadata) -> Result<PolicySpec, RemoteError> {
    let space = match m.action_space.as_str() {
        "joint-positions" => ActionSpace::JointPositions,
        "ee-delta" => ActionSpace::EeDelta,
        "ee-absolute" => ActionSpace::EeAbsolute,
        other => {
            return Err(RemoteError::Metadata(format!(
                "action space {other:?} is not one hymes steers (joint-positions, ee-delta, ee-absolute)"
            )));
        }
    };
    let mut normalization = Normalization::identity(m.padded_dim);
    for k in 0..m.action_dim {
        normalization.mean[k] = f64::from(m.mean[k]);
        normalization.std[k] = f64::from(m.std[k]);
    }
    Ok(PolicySpec {
        horizon: m.chunk,
        action_dim: m.action_dim,
        field_dim: m.padded_dim,
        steps: m.steps,
        convention: m.time,
        normalization,
        space,
        delta_scale_m: m.delta_scale_m,
        gripper: m.gripper,
        needs: Needs {
            vector: None,
            state: (m.state_dim > 0).then_some(m.state_dim),
            cameras: m.images.clone(),
        },
        fixed_batch: false,
    })
}

impl VelocityField for RemotePolicy {
    fn horizon(&self) -> usize {
        self.metadata.chunk
    }

    /// The field's columns are the padded ones (the real actions are the first
    /// `metadata.action_dim`).
    #[allow(clippy::misnamed_getters)]
    fn action_dim(&self) -> usize {
        self.metadata.padded_dim
    }

    fn context_dim(&self) -> usize {
        0
    }

    fn velocity(
        &mut self,
        x: &[f32],
        time: &[f32],
        context: &[f32],
        out: &mut [f32],
    ) -> Result<(), FieldError> {
        let batch = hymes_policy::field::check_shapes(self, x, time, context, out)?;
        let prefix = self.live_prefix(batch)?;
        let result = self
            .connection()
            .and_then(|c| c.velocity(prefix, x, time, out));
        result.map_err(|e| self.failed(e))
    }
}

impl MotorPolicy for RemotePolicy {
    fn spec(&self) -> &PolicySpec {
        &self.spec
    }

    fn condition(&mut self, rows: &[PolicyObservation<'_>]) -> Result<Vec<f32>, FieldError> {
        let request = self.prefix_request(rows)?;
        let previous = self.prefix.take();
        let result = self.connection().and_then(|c| {
            if let Some((id, _)) = previous {
                c.release(id)?;
            }
            c.prefix(&request)
        });
        match result {
            Ok(id) => {
                self.prefix = Some((id, rows.len()));
                Ok(Vec::new())
            }
            Err(e) => Err(self.failed(e)),
        }
    }

    fn max_batch(&self) -> Option<usize> {
        Some(self.metadata.max_batch)
    }

    fn reference_sample(&mut self, noise: &[f32]) -> Option<Result<Vec<f32>, FieldError>> {
        let n = self.metadata.chunk * self.metadata.padded_dim;
        let batch = noise.len() / n.max(1);
        let prefix = match self.live_prefix(batch) {
            Ok(p) => p,
            Err(e) => return Some(Err(e)),
        };
        let result = self
            .connection()
            .and_then(|c| c.sample(prefix, noise, batch));
        Some(result.map_err(|e| self.failed(e)))
    }
}
