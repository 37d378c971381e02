//! `hymes:program@0.1.0`, world `memory-program`: every call carries the whole memory, the
//! instruction and the named keypoints; `update` returns the whole memory.

use wasmtime::Store;

use super::{Answer, Conv, Guest, Held, Next};
use crate::guest_state::GuestState;
use crate::types::{self as host, Constraint, Evidence, Judgment, Memory, Observation};

wasmtime::component::bindgen!({
    path: "../../wit/v0.1.0",
    world: "memory-program",
    additional_derives: [PartialEq],
});

use hymes::program::types as wire;

super::linked!();
super::conv::shared!(wire <-> host);
// 0.3.0 added `asked-at`.
super::conv::down! { wire <- host: VlmVerdict { question, done, confidence } }
super::conv::down! { wire <- host:
    Keypoint { name, position, visible, confidence }
    Observation { step, time_s, proprio, keypoints, cue }
    Evidence { step, proprio, chunks, keypoints, vlm }
}

impl Guest for MemoryProgram {
    fn init(
        &self,
        store: &mut Store<GuestState>,
        instruction: &str,
        _names: &[String],
        observation: &Observation,
    ) -> Answer<Memory> {
        let observation: wire::Observation = observation.clone().conv();
        Ok(self
            .hymes_program_program()
            .call_init(store, instruction, &observation)?
            .map(Conv::conv))
    }

    fn select(
        &self,
        store: &mut Store<GuestState>,
        held: &Held<'_>,
        observation: &Observation,
    ) -> Answer<Constraint> {
        let memory: wire::Memory = held.memory.clone().conv();
        let observation: wire::Observation = observation.clone().conv();
        Ok(self
            .hymes_program_program()
            .call_select(store, &memory, &observation, held.instruction)?
            .map(Conv::conv))
    }

    fn verify(
        &self,
        store: &mut Store<GuestState>,
        held: &Held<'_>,
        evidence: &Evidence,
    ) -> Answer<Judgment> {
        let memory: wire::Memory = held.memory.clone().conv();
        let evidence: wire::Evidence = evidence.clone().conv();
        Ok(self
            .hymes_program_program()
            .call_verify(store, &memory, &evidence)?
            .map(Conv::conv))
    }

    fn update(
        &self,
        store: &mut Store<GuestState>,
        held: &Held<'_>,
        event: bool,
        observation: &Observation,
    ) -> Answer<Next> {
        let memory: wire::Memory = held.memory.clone().conv();
        let observation: wire::Observation = observation.clone().conv();
        Ok(self
            .hymes_program_program()
            .call_update(store, &memory, event, &observation)?
            .map(|m| Next::Whole(m.conv())))
    }
}
