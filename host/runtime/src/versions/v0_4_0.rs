//! `hymes:program@0.4.0`, world `memory-program`, the newest: [`crate::types`] are its types, so
//! nothing converts but what the host keeps in its own form. Keypoints (named, in the host's
//! observations and evidence) travel as the columns of one `sightings` record, and the
//! verification window's proprioception as the columns of one `proprio-window`: what a program
//! in a language whose records are objects (Python) would otherwise build 35-45 of per call.

use wasmtime::Store;

use super::{Answer, Conv, Guest, Held, Next};
use crate::guest_state::GuestState;
use crate::types::{self as host, Constraint, Evidence, Judgment, Memory, Observation};

wasmtime::component::bindgen!({
    path: "../../wit/v0.4.0",
    world: "memory-program",
    additional_derives: [PartialEq, serde::Serialize, serde::Deserialize],
});

use hymes::program::types as wire;

super::linked!();
// The host keeps its own VLM answer (older traces lack `asked_at`); 0.4.0's has the same fields.
super::conv::down! { wire <- host: VlmVerdict { question, asked_at, done, confidence } }

/// Little-endian f64s as bytes (0.4.0's numeric columns).
fn f64_bytes(values: impl IntoIterator<Item = f64>, capacity: usize) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(8 * capacity);
    for v in values {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    bytes
}

/// Keypoints as columns, in their order (the names went in `sync`).
fn sightings(keypoints: &[host::Keypoint]) -> wire::Sightings {
    let positions = keypoints
        .iter()
        .flat_map(|k| [k.position.x, k.position.y, k.position.z]);
    let mut confidence = Vec::with_capacity(4 * keypoints.len());
    for k in keypoints {
        confidence.extend_from_slice(&k.confidence.to_le_bytes());
    }
    wire::Sightings {
        positions: f64_bytes(positions, 3 * keypoints.len()),
        visible: keypoints.iter().map(|k| u8::from(k.visible)).collect(),
        confidence,
    }
}

/// The window's proprioception as columns. An arm reports the same joints at every instant; if
/// an entry had fewer, its missing joints would read 0 (and extra ones are cut), so that entry j
/// is always at `j * joints`.
fn window(proprio: &[host::Proprio]) -> wire::ProprioWindow {
    let joints = proprio
        .iter()
        .map(|p| p.joints_rad.len())
        .max()
        .unwrap_or(0);
    let joints_rad = proprio
        .iter()
        .flat_map(|p| (0..joints).map(|i| p.joints_rad.get(i).copied().unwrap_or(0.0)));
    let ee = proprio
        .iter()
        .flat_map(|p| [p.ee_position.x, p.ee_position.y, p.ee_position.z]);
    wire::ProprioWindow {
        joints: u32::try_from(joints).unwrap_or(u32::MAX),
        joints_rad: f64_bytes(joints_rad, joints * proprio.len()),
        ee_positions: f64_bytes(ee, 3 * proprio.len()),
        gripper: f64_bytes(proprio.iter().map(|p| p.gripper), proprio.len()),
    }
}

/// An observation as 0.4.0 carries it.
pub(crate) fn wire_observation(o: &Observation) -> wire::Observation {
    wire::Observation {
        step: o.step,
        time_s: o.time_s,
        proprio: o.proprio.clone(),
        keypoints: sightings(&o.keypoints),
        cue: o.cue.clone(),
    }
}

/// Evidence as 0.4.0 carries it.
pub(crate) fn wire_evidence(e: &Evidence) -> wire::Evidence {
    wire::Evidence {
        step: e.step,
        proprio: window(&e.proprio),
        chunks: e.chunks.clone(),
        keypoints: sightings(&e.keypoints),
        vlm: e.vlm.clone().conv(),
    }
}

impl Guest for MemoryProgram {
    fn init(
        &self,
        store: &mut Store<GuestState>,
        instruction: &str,
        names: &[String],
        observation: &Observation,
    ) -> Answer<Memory> {
        self.hymes_program_program().call_init(
            store,
            instruction,
            names,
            &wire_observation(observation),
        )
    }

    fn select(
        &self,
        store: &mut Store<GuestState>,
        held: &Held<'_>,
        observation: &Observation,
    ) -> Answer<Constraint> {
        self.hymes_program_program()
            .call_select(store, held.sync, &wire_observation(observation))
    }

    fn verify(
        &self,
        store: &mut Store<GuestState>,
        held: &Held<'_>,
        evidence: &Evidence,
    ) -> Answer<Judgment> {
        self.hymes_program_program()
            .call_verify(store, held.sync, &wire_evidence(evidence))
    }

    fn update(
        &self,
        store: &mut Store<GuestState>,
        held: &Held<'_>,
        event: bool,
        observation: &Observation,
    ) -> Answer<Next> {
        Ok(self
            .hymes_program_program()
            .call_update(store, held.sync, event, &wire_observation(observation))?
            .map(Next::Patch))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn proprio(joints: &[f64], z: f64) -> host::Proprio {
        host::Proprio {
            joints_rad: joints.to_vec(),
            ee_position: host::Vec3 { x: 0.1, y: 0.2, z },
            gripper: z,
        }
    }

    fn numbers(bytes: &[u8]) -> Vec<f64> {
        bytes
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
            .collect()
    }

    #[test]
    fn keypoints_and_the_window_travel_as_little_endian_columns_in_order() {
        let keypoint = |name: &str, x: f64, visible: bool| host::Keypoint {
            name: name.into(),
            position: host::Vec3 { x, y: -x, z: 0.5 },
            visible,
            confidence: 0.25,
        };
        let s = sightings(&[keypoint("a", 1.0, true), keypoint("b", 2.0, false)]);
        assert_eq!(numbers(&s.positions), [1.0, -1.0, 0.5, 2.0, -2.0, 0.5]);
        assert_eq!(s.visible, [1, 0]);
        assert_eq!(
            s.confidence,
            [0.25f32.to_le_bytes(), 0.25f32.to_le_bytes()].concat()
        );
        let w = window(&[proprio(&[1.0, 2.0], 0.3), proprio(&[3.0, 4.0], 0.4)]);
        assert_eq!(w.joints, 2);
        assert_eq!(numbers(&w.joints_rad), [1.0, 2.0, 3.0, 4.0]);
        assert_eq!(numbers(&w.ee_positions), [0.1, 0.2, 0.3, 0.1, 0.2, 0.4]);
        assert_eq!(numbers(&w.gripper), [0.3, 0.4]);
        // An entry short of joints keeps the others in place.
        let w = window(&[proprio(&[1.0], 0.3), proprio(&[3.0, 4.0], 0.4)]);
        assert_eq!(numbers(&w.joints_rad), [1.0, 0.0, 3.0, 4.0]);
        let empty = window(&[]);
        assert_eq!((empty.joints, empty.gripper.len()), (0, 0));
    }
}
