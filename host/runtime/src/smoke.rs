//! A synthetic tabletop scene for smoke calls: enough for a program to build a plan and answer
//! each of its functions once, without a simulator.

use crate::types::{Evidence, Keypoint, Observation, Proprio, Vec3};

/// Named points a tabletop program may refer to, at plausible positions in front of an SO-101.
const KEYPOINTS: &[(&str, [f64; 3])] = &[
    ("button", [0.22, 0.06, 0.02]),
    ("tomato sauce", [0.20, -0.10, 0.05]),
    ("cookies", [0.26, 0.02, 0.02]),
    ("bowl drainer", [0.16, 0.16, 0.03]),
    ("butter", [0.24, -0.05, 0.02]),
    ("plate 1", [0.18, -0.14, 0.01]),
    ("plate 2", [0.18, 0.14, 0.01]),
];

/// The default smoke instruction.
pub const INSTRUCTION: &str = "press the button twice";

/// An observation of the synthetic scene at `step`.
pub fn observation(step: u32) -> Observation {
    Observation {
        step,
        time_s: f64::from(step) * 0.1,
        proprio: proprio(),
        keypoints: KEYPOINTS
            .iter()
            .map(|(name, [x, y, z])| Keypoint {
                name: (*name).into(),
                position: Vec3 {
                    x: *x,
                    y: *y,
                    z: *z,
                },
                visible: true,
                confidence: 1.0,
            })
            .collect(),
        cue: None,
    }
}

fn proprio() -> Proprio {
    Proprio {
        joints_rad: vec![0.0; 5],
        ee_position: Vec3 {
            x: 0.2,
            y: 0.0,
            z: 0.15,
        },
        gripper: 1.0,
    }
}

/// Evidence for a query at `step`: three samples of a resting arm, no VLM verdict.
pub fn evidence(step: u32) -> Evidence {
    let obs = observation(step);
    Evidence {
        step,
        proprio: vec![proprio(); 3],
        chunks: Vec::new(),
        keypoints: obs.keypoints,
        vlm: None,
    }
}
