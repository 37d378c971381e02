//! The arena's views as the program interface's types (WIT `observation`, `proprio`, `keypoint`).

use hymes_arena::{Keypoint as ArenaKeypoint, ProgramObservation, Proprio as ArenaProprio};
use hymes_runtime::types::{Keypoint, Observation, Proprio, Vec3};

fn vec3([x, y, z]: [f64; 3]) -> Vec3 {
    Vec3 { x, y, z }
}

/// WIT `proprio` from the arena's.
pub fn proprio(p: &ArenaProprio) -> Proprio {
    Proprio {
        joints_rad: p.joints_rad.to_vec(),
        ee_position: vec3(p.ee_position_m),
        gripper: p.gripper,
    }
}

/// WIT `keypoint` from the arena's.
pub fn keypoint(k: &ArenaKeypoint) -> Keypoint {
    Keypoint {
        name: k.name.clone(),
        position: vec3(k.position_m),
        visible: k.visible,
        confidence: k.confidence,
    }
}

/// WIT `observation` from the arena's program view.
pub fn observation(o: &ProgramObservation) -> Observation {
    Observation {
        step: o.step,
        time_s: o.time_s,
        proprio: proprio(&o.proprio),
        keypoints: o.keypoints.iter().map(keypoint).collect(),
        cue: o.cue.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_task_observation_converts_field_for_field() {
        for task in hymes_arena::registry() {
            let arena = hymes_arena::Arena::new(&task, 3);
            let o = arena.program_observation();
            let w = observation(&o);
            assert_eq!(w.step, o.step);
            assert_eq!(w.keypoints.len(), o.keypoints.len());
            for (a, b) in o.keypoints.iter().zip(&w.keypoints) {
                assert_eq!(a.name, b.name);
                assert_eq!(a.position_m, [b.position.x, b.position.y, b.position.z]);
                assert_eq!(a.visible, b.visible);
            }
            assert_eq!(w.proprio.joints_rad, o.proprio.joints_rad.to_vec());
            assert_eq!(w.proprio.gripper, o.proprio.gripper);
            assert_eq!(w.cue, o.cue);
        }
    }
}
