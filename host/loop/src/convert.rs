//! The seams' views as the program interface's types (WIT `observation`, `proprio`, `keypoint`).

use hymes_env::{Keypoint as EnvKeypoint, Percept, Proprio as EnvProprio};
use hymes_runtime::types::{Keypoint, Observation, Proprio, Vec3};

fn vec3([x, y, z]: [f64; 3]) -> Vec3 {
    Vec3 { x, y, z }
}

/// WIT `proprio` from the environment's.
pub fn proprio(p: &EnvProprio) -> Proprio {
    Proprio {
        joints_rad: p.joints_rad.clone(),
        ee_position: vec3(p.ee_position_m),
        gripper: p.gripper,
    }
}

/// WIT `keypoint` from perception's.
pub fn keypoint(k: &EnvKeypoint) -> Keypoint {
    Keypoint {
        name: k.name.clone(),
        position: vec3(k.position_m),
        visible: k.visible,
        confidence: k.confidence,
    }
}

/// WIT `observation`: the robot's proprioception and what perception reports, nothing else.
pub fn observation(
    step: u32,
    time_s: f64,
    proprio_now: &EnvProprio,
    percept: &Percept,
) -> Observation {
    Observation {
        step,
        time_s,
        proprio: proprio(proprio_now),
        keypoints: percept.keypoints.iter().map(keypoint).collect(),
        cue: percept.cue.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_observation_converts_field_for_field() {
        let p = EnvProprio {
            joints_rad: vec![0.1, 0.2, 0.3, 0.4, 0.5],
            ee_position_m: [0.2, 0.0, 0.1],
            gripper: 0.7,
        };
        let percept = Percept {
            keypoints: vec![EnvKeypoint {
                name: "plate 1".into(),
                position_m: [0.21, 0.1, 0.02],
                visible: false,
                confidence: 0.4,
            }],
            cue: Some("3".into()),
        };
        let w = observation(12, 0.4, &p, &percept);
        assert_eq!((w.step, w.time_s), (12, 0.4));
        assert_eq!(w.proprio.joints_rad, p.joints_rad);
        assert_eq!(w.proprio.gripper, 0.7);
        assert_eq!(w.keypoints.len(), 1);
        let k = &w.keypoints[0];
        assert_eq!(k.name, "plate 1");
        assert_eq!(
            [k.position.x, k.position.y, k.position.z],
            [0.21, 0.1, 0.02]
        );
        assert!(!k.visible);
        assert_eq!(k.confidence, 0.4);
        assert_eq!(w.cue.as_deref(), Some("3"));
    }
}
