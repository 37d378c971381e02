//! Observation adapters: a client's request map -> what the program and the policy see, by the
//! policy's action space.
//!
//! | action space | client | state | rows sent |
//! |---|---|---|---|
//! | `ee-delta` | openpi's LIBERO runtime, RoboMemArena | `observation/state` (8): eef position (3), axis-angle (3), gripper finger qpos (2) | 7: xyz delta, rotation delta, gripper (-1 open, +1 closed) |
//! | `joint-positions` | an SO-101 (the arena's arm) | `observation/state` (6): five joints then the jaw, radians | 6: the same, absolute |
//!
//! Every request needs `observation/state` (a float ndarray, `<f4` or `<f8`, finite) and `prompt`
//! (a string). Images (`observation/image`, `observation/wrist_image`, and any other uint8
//! (H, W, 3) arrays) are read only when the policy asks for cameras; other keys (RoboMemArena's
//! histories, nested maps, bool arrays) are accepted and not read.
//!
//! Keypoints: a [`Perception`] hook says what a detector reports in view for a request (by
//! default [`RequestKeypoints`]: the client's own `hymes/keypoints`), and the session's tracker
//! (`hymes_env::SimulatedDetector`, the one every path uses) turns those reports into what the
//! program sees: an item exists once reported visible, keeps its last reported position once out
//! of view, marked not visible, with a confidence that decays; `hymes serve --keypoint-noise`
//! and the rate flags add a simulated detector's errors (none by default: a lab's detector errs
//! on its own). openpi's clients send none, so under LIBERO a program has proprioception and the
//! prompt.

use hymes_env::{CameraView, Sighting};
use hymes_policy::adapter::{EeDelta, GripperChannel};
use hymes_policy::{ActionAdapter, CameraNeed, Needs, PolicySpec, RgbFrame, SafetyEnvelope};
use hymes_remote::codec::{self, Array, Dtype};
use hymes_runtime::types::{Observation, Proprio, Vec3};
use nalgebra::Vector3;
use rmpv::Value;

/// The key of the robot's state in a request.
pub const STATE: &str = "observation/state";
/// The key of the instruction.
pub const PROMPT: &str = "prompt";
/// The key of the flat observation vector a policy without a camera may read.
pub const VECTOR: &str = "observation/vector";
/// Camera keys read in this order when the policy asks for frames.
pub const IMAGES: [&str; 5] = [
    "observation/image",
    "observation/wrist_image",
    "base_0_rgb",
    "left_wrist_0_rgb",
    "right_wrist_0_rgb",
];
/// The optional key that starts a new episode on the same connection (`true`).
pub const RESET: &str = "hymes/reset";
/// The optional key of client-side keypoints ([`RequestKeypoints`]).
pub const KEYPOINTS: &str = "hymes/keypoints";

/// What is wrong with a request; the text frame the client gets says it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BadRequest {
    #[error("not msgpack: {0}")]
    NotMsgpack(String),
    #[error("the request is not a msgpack map")]
    NotMap,
    #[error("`{0}` is missing")]
    Missing(String),
    #[error("`{key}`: {reason}")]
    Invalid { key: String, reason: String },
}

fn invalid(key: &str, reason: impl Into<String>) -> BadRequest {
    BadRequest::Invalid {
        key: key.into(),
        reason: reason.into(),
    }
}

/// A perception hook: what a detector reports in view for one request (the session's tracker
/// keeps what it reported before).
pub trait Perception: Send + Sync + std::fmt::Debug {
    fn view(&self, request: &Value) -> Result<CameraView, BadRequest>;
}

/// The most entries `hymes/keypoints` may hold (a scene's objects are a few dozen).
pub const MAX_KEYPOINTS: usize = 256;
/// The longest keypoint name, bytes.
pub const MAX_KEYPOINT_NAME_BYTES: usize = 128;

/// Keypoints the client sends itself under `hymes/keypoints` (a client with its own detector,
/// or a simulator's gated by line of sight): a map from a name to either
/// - a float ndarray (3,): in view at that position, or
/// - a map `{"position": ndarray (3,), "visible": bool, "confidence": float}`, each optional but
///   `position` when visible: `visible: false` reports the item out of view now (the program
///   keeps its last reported position, or never sees it if it was never reported visible);
///   `confidence` (0..1) is the detector's own, kept while in view.
///
/// Positions are in the frame of the robot's proprioception (`observation/state`'s end-effector
/// position), metres. A request without the key reports nothing in view.
#[derive(Debug, Clone, Copy, Default)]
pub struct RequestKeypoints;

impl Perception for RequestKeypoints {
    fn view(&self, request: &Value) -> Result<CameraView, BadRequest> {
        let Some(value) = codec::get(request, KEYPOINTS) else {
            return Ok(CameraView::default());
        };
        let Value::Map(pairs) = value else {
            return Err(invalid(KEYPOINTS, "not a map of name -> position"));
        };
        if pairs.len() > MAX_KEYPOINTS {
            return Err(invalid(
                KEYPOINTS,
                format!("{} entries, more than {MAX_KEYPOINTS}", pairs.len()),
            ));
        }
        let mut in_view = Vec::with_capacity(pairs.len());
        for (k, v) in pairs {
            let name = match k {
                Value::String(s) => s.as_str(),
                _ => None,
            }
            .ok_or_else(|| invalid(KEYPOINTS, "a name is not a string"))?;
            if name.len() > MAX_KEYPOINT_NAME_BYTES {
                return Err(invalid(
                    KEYPOINTS,
                    format!(
                        "a name of {} bytes, more than {MAX_KEYPOINT_NAME_BYTES}",
                        name.len()
                    ),
                ));
            }
            let key = format!("{KEYPOINTS}.{name}");
            if name.trim().is_empty() {
                return Err(invalid(&key, "an empty name"));
            }
            if in_view.iter().any(|s: &Sighting| s.name == name) {
                return Err(invalid(&key, "reported twice"));
            }
            if let Some(sighting) = reported(name, v, &key)? {
                in_view.push(sighting);
            }
        }
        Ok(CameraView {
            in_view,
            text: None,
        })
    }
}

/// One entry of `hymes/keypoints`: a sighting, or None when it reports the item out of view.
fn reported(name: &str, value: &Value, key: &str) -> Result<Option<Sighting>, BadRequest> {
    let is_entry = match value {
        Value::Map(pairs) => pairs
            .iter()
            .all(|(k, _)| matches!(k.as_str(), Some("position" | "visible" | "confidence"))),
        _ => false,
    };
    if !is_entry {
        let p = floats(&array(value, key)?, key, &[3])?;
        return Ok(Some(Sighting::new(name, [p[0], p[1], p[2]])));
    }
    let visible = match codec::get(value, "visible") {
        None => true,
        Some(Value::Boolean(b)) => *b,
        Some(other) => {
            return Err(invalid(
                &format!("{key}.visible"),
                format!("a {}, not a bool", describe(other)),
            ));
        }
    };
    let confidence = match codec::get(value, "confidence") {
        None => None,
        Some(v) => {
            let c = v
                .as_f64()
                .filter(|c| c.is_finite() && (0.0..=1.0).contains(c));
            Some(c.ok_or_else(|| {
                invalid(
                    &format!("{key}.confidence"),
                    format!("{v} is not a number in 0..1"),
                )
            })? as f32)
        }
    };
    if !visible {
        return Ok(None);
    }
    let pkey = format!("{key}.position");
    let position = codec::get(value, "position")
        .ok_or_else(|| invalid(&pkey, "missing: a visible keypoint needs its position"))?;
    let p = floats(&array(position, &pkey)?, &pkey, &[3])?;
    Ok(Some(Sighting {
        name: name.to_string(),
        position_m: [p[0], p[1], p[2]],
        confidence,
    }))
}

/// An ndarray as openpi's msgpack-numpy writes it: a map with bin keys. A map with str keys is
/// not one (openpi's own unpacker leaves it a plain dict): it is refused with that reason.
fn array(value: &Value, key: &str) -> Result<Array, BadRequest> {
    if let Value::Map(pairs) = value
        && pairs.iter().any(|(k, _)| k.as_str() == Some("__ndarray__"))
    {
        return Err(invalid(
            key,
            "an ndarray map with str keys: msgpack-numpy writes its keys as bin",
        ));
    }
    Array::from_value(value, key).map_err(|e| match e {
        codec::CodecError::Invalid { key, reason } => BadRequest::Invalid { key, reason },
        e => invalid(key, e.to_string()),
    })
}

/// The finite numbers of a float array of exactly `shape`.
fn floats(a: &Array, key: &str, shape: &[usize]) -> Result<Vec<f64>, BadRequest> {
    let values = a.to_f64().ok_or_else(|| {
        invalid(
            key,
            format!("dtype {} is not a float array (<f4 or <f8)", a.dtype.name()),
        )
    })?;
    if a.shape != shape {
        return Err(invalid(
            key,
            format!("shape {:?}, expected {shape:?}", a.shape),
        ));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(invalid(key, format!("entry {i} is not finite")));
    }
    Ok(values)
}

/// How a policy's action space meets its clients.
#[derive(Debug, Clone, PartialEq)]
pub enum Space {
    /// LIBERO's end-effector deltas (openpi's LIBERO runtime, RoboMemArena).
    EeDelta {
        /// Metres per action unit (the policy's `delta_scale_m`).
        scale: f64,
        gripper: GripperChannel,
        /// Numbers a row (7).
        dim: usize,
    },
    /// SO-101 joint positions (five joints then the jaw, radians).
    So101Joints,
}

/// The Panda's finger travel in LIBERO: each finger's qpos runs from 0 (closed) to about 0.04 m
/// (open), the two with opposite signs.
const PANDA_FINGER_OPEN_M: f64 = 0.04;
/// LIBERO's state: eef position (3), axis-angle (3), finger qpos (2).
const LIBERO_STATE: usize = 8;
/// LIBERO's control rate (robosuite's default control frequency), Hz.
const LIBERO_HZ: f64 = 20.0;
/// The arena's SO-101 control rate, Hz (hymes-arena's step).
const SO101_HZ: f64 = 30.0;

impl Space {
    /// The space of a policy of `spec` (a local folder's manifest or a velocity server's
    /// metadata, [`PolicySpec::delta_scale_m`] and [`PolicySpec::gripper`] included). An
    /// `ee-delta` policy must say both: what a bare `ws://` address cannot.
    pub fn of(spec: &PolicySpec) -> Result<Space, String> {
        use hymes_policy::policy::ActionSpace as A;
        match spec.space {
            A::EeDelta => {
                let missing = |field: &str, what: &str| {
                    format!(
                        "an ee-delta policy served to LIBERO clients needs {what} (`{field}`: a velocity server sends it in its metadata, a policy folder in [actions]); this one has none"
                    )
                };
                let gripper = spec.gripper.ok_or_else(|| {
                    missing("gripper", "the gripper's convention (index, closed, open)")
                })?;
                let scale = spec.delta_scale_m.ok_or_else(|| {
                    missing("delta_scale_m", "its EE-delta scale in metres per unit")
                })?;
                if spec.action_dim < 7 || gripper.index >= spec.action_dim {
                    return Err(format!(
                        "an ee-delta policy for LIBERO has 7 action columns (xyz, rotation, gripper); this one has {} with the gripper at {}",
                        spec.action_dim, gripper.index
                    ));
                }
                Ok(Space::EeDelta {
                    scale,
                    gripper,
                    dim: spec.action_dim,
                })
            }
            A::JointPositions => Ok(Space::So101Joints),
            A::EeAbsolute => {
                Err("hymes serve has no client adapter for ee-absolute policies yet".into())
            }
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Space::EeDelta { .. } => "ee-delta",
            Space::So101Joints => "joint-positions",
        }
    }

    /// Numbers of `observation/state`.
    pub fn state_dim(&self) -> usize {
        match self {
            Space::EeDelta { .. } => LIBERO_STATE,
            Space::So101Joints => 6,
        }
    }

    /// Numbers a row of actions.
    pub fn action_dim(&self) -> usize {
        match self {
            Space::EeDelta { dim, .. } => *dim,
            Space::So101Joints => 6,
        }
    }

    /// Control periods a second.
    pub fn control_hz(&self) -> f64 {
        match self {
            Space::EeDelta { .. } => LIBERO_HZ,
            Space::So101Joints => SO101_HZ,
        }
    }

    /// The safety envelope of the rows sent: joint limits and step limits for the SO-101; each
    /// delta within the controller's [-1, 1] for LIBERO (its OSC clips there too).
    pub fn envelope(&self) -> SafetyEnvelope {
        match self {
            Space::EeDelta { dim, .. } => SafetyEnvelope {
                lower: vec![-1.0; *dim],
                upper: vec![1.0; *dim],
                max_step: vec![f64::INFINITY; *dim],
            },
            Space::So101Joints => SafetyEnvelope::so101(),
        }
    }

    /// The robot's proprioception from a state of [`state_dim`](Self::state_dim) numbers.
    fn proprio(&self, state: &[f64]) -> Proprio {
        match self {
            Space::EeDelta { .. } => {
                let opening = ((state[6] - state[7]) / (2.0 * PANDA_FINGER_OPEN_M)).clamp(0.0, 1.0);
                Proprio {
                    joints_rad: Vec::new(),
                    ee_position: Vec3 {
                        x: state[0],
                        y: state[1],
                        z: state[2],
                    },
                    gripper: opening,
                }
            }
            Space::So101Joints => {
                let p =
                    hymes_so101::tcp_position(&[state[0], state[1], state[2], state[3], state[4]]);
                Proprio {
                    joints_rad: state[..5].to_vec(),
                    ee_position: Vec3 {
                        x: p.x,
                        y: p.y,
                        z: p.z,
                    },
                    gripper: hymes_so101::gripper_opening(state[5]),
                }
            }
        }
    }

    /// The row that holds the arm: no motion and the gripper as it is (ee-delta), or the
    /// current joints (SO-101).
    fn hold(&self, state: &[f64], proprio: &Proprio) -> Vec<f64> {
        match self {
            Space::EeDelta { gripper, dim, .. } => {
                let mut row = vec![0.0; *dim];
                row[gripper.index] = if proprio.gripper >= 0.5 {
                    gripper.open
                } else {
                    gripper.closed
                };
                row
            }
            Space::So101Joints => state.to_vec(),
        }
    }

    /// The adapter from this request's chunk to the end effector.
    fn adapter(&self, proprio: &Proprio) -> ActionAdapter {
        match self {
            Space::EeDelta { scale, gripper, .. } => ActionAdapter::EeDelta(EeDelta {
                start: Vector3::new(
                    proprio.ee_position.x,
                    proprio.ee_position.y,
                    proprio.ee_position.z,
                ),
                scale: *scale,
                gripper: Some(*gripper),
            }),
            Space::So101Joints => hymes_policy::so101_adapter(),
        }
    }
}

/// One request, read.
#[derive(Debug)]
pub struct Request {
    pub prompt: String,
    /// `observation/state`, as sent.
    pub state: Vec<f64>,
    /// The program's view (its step and time are the session's to set).
    pub observation: Observation,
    /// What the detector reports in view (the session's tracker makes the program's keypoints
    /// of it).
    pub view: CameraView,
    /// What the policy reads.
    pub vector: Vec<f32>,
    pub frames: Vec<RgbFrame>,
    pub adapter: ActionAdapter,
    pub hold: Vec<f64>,
    /// The client asked for a new episode.
    pub reset: bool,
    /// Every top-level key with what it held (`<f8 [8]`, `str`, `map`, ...), in the client's
    /// order: what the server saw, for logs and tests.
    pub schema: Vec<(String, String)>,
}

/// What a value is, in a word or two.
fn describe(value: &Value) -> String {
    match value {
        Value::String(_) => "str".into(),
        Value::Boolean(_) => "bool".into(),
        Value::Integer(_) => "int".into(),
        Value::F32(_) | Value::F64(_) => "float".into(),
        Value::Binary(_) => "bin".into(),
        Value::Array(_) => "array".into(),
        Value::Nil => "nil".into(),
        Value::Ext(..) => "ext".into(),
        Value::Map(_) => match Array::from_value(value, "") {
            Ok(a) => format!("{} {:?}", a.dtype.name(), a.shape),
            Err(_) => "map".into(),
        },
    }
}

/// Reads one request's bytes for a policy of `space` that `needs` these inputs.
pub fn read(
    bytes: &[u8],
    space: &Space,
    needs: &Needs,
    perception: &dyn Perception,
) -> Result<Request, BadRequest> {
    let value = codec::from_bytes(bytes).map_err(|e| match e {
        codec::CodecError::NotMap => BadRequest::NotMap,
        e => BadRequest::NotMsgpack(e.to_string().trim_start_matches("not msgpack: ").into()),
    })?;
    let Value::Map(pairs) = &value else {
        return Err(BadRequest::NotMap);
    };
    let schema = pairs
        .iter()
        .map(|(k, v)| {
            let key = match k {
                Value::String(s) => s.as_str().unwrap_or("?").to_string(),
                Value::Binary(b) => String::from_utf8_lossy(b).into_owned(),
                other => other.to_string(),
            };
            (key, describe(v))
        })
        .collect();
    let prompt = match codec::get(&value, PROMPT) {
        None => return Err(BadRequest::Missing(PROMPT.into())),
        Some(Value::String(s)) => s
            .as_str()
            .ok_or_else(|| invalid(PROMPT, "not valid UTF-8"))?
            .to_string(),
        Some(other) => return Err(invalid(PROMPT, format!("a {}, not a str", describe(other)))),
    };
    let state_value = codec::get(&value, STATE).ok_or_else(|| BadRequest::Missing(STATE.into()))?;
    let state = floats(&array(state_value, STATE)?, STATE, &[space.state_dim()])?;
    let proprio = space.proprio(&state);
    let vector = match needs.vector {
        None => Vec::new(),
        Some(dim) => match codec::get(&value, VECTOR) {
            Some(v) => floats(&array(v, VECTOR)?, VECTOR, &[dim])?
                .into_iter()
                .map(|x| x as f32)
                .collect(),
            None if dim == state.len() => state.iter().map(|x| *x as f32).collect(),
            None => {
                return Err(invalid(
                    VECTOR,
                    format!("missing: the policy reads a {dim}-number observation vector"),
                ));
            }
        },
    };
    let frames = frames(&value, &needs.cameras)?;
    let reset = match codec::get(&value, RESET) {
        None => false,
        Some(Value::Boolean(b)) => *b,
        Some(other) => return Err(invalid(RESET, format!("a {}, not a bool", describe(other)))),
    };
    let view = perception.view(&value)?;
    Ok(Request {
        prompt,
        adapter: space.adapter(&proprio),
        hold: space.hold(&state, &proprio),
        observation: Observation {
            step: 0,
            time_s: 0.0,
            proprio,
            keypoints: Vec::new(),
            cue: None,
        },
        state,
        view,
        vector,
        frames,
        reset,
        schema,
    })
}

/// The frames a policy asks for: the request's uint8 (H, W, 3) images in [`IMAGES`]' order,
/// one per camera, resized (nearest pixel) to the size the policy names.
fn frames(value: &Value, cameras: &[CameraNeed]) -> Result<Vec<RgbFrame>, BadRequest> {
    if cameras.is_empty() {
        return Ok(Vec::new());
    }
    let mut images = Vec::new();
    for key in IMAGES {
        let Some(v) = codec::get(value, key) else {
            continue;
        };
        let a = array(v, key)?;
        if a.dtype != Dtype::U8 || a.shape.len() != 3 || a.shape[2] != 3 {
            return Err(invalid(
                key,
                format!(
                    "{} {:?} is not an image (uint8 (H, W, 3))",
                    a.dtype.name(),
                    a.shape
                ),
            ));
        }
        images.push(RgbFrame {
            width: a.shape[1] as u32,
            height: a.shape[0] as u32,
            rgb: a.data,
        });
    }
    if images.len() < cameras.len() {
        return Err(invalid(
            IMAGES[images.len().min(IMAGES.len() - 1)],
            format!(
                "missing: the policy reads {} camera(s), the request has {}",
                cameras.len(),
                images.len()
            ),
        ));
    }
    Ok(images
        .into_iter()
        .zip(cameras)
        .map(|(f, c)| f.resized(c.width, c.height))
        .collect())
}
