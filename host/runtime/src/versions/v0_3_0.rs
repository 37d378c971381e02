//! `hymes:program@0.3.0`, world `memory-program`, the newest: [`crate::types`] are its types, so
//! nothing converts but the four the host keeps in its own form (named keypoints in observations
//! and evidence; a VLM answer that reads older traces).

use wasmtime::Store;

use super::{Answer, Guest, Held, Next};
use crate::guest_state::GuestState;
use crate::types::{self as host, Constraint, Evidence, Judgment, Memory, Observation};
use crate::versions::Conv;

wasmtime::component::bindgen!({
    path: "../../wit/v0.3.0",
    world: "memory-program",
    additional_derives: [PartialEq, serde::Serialize, serde::Deserialize],
});

use hymes::program::types as wire;

super::linked!();
super::sightings!();

/// A VLM answer as 0.3.0 carries it: with the step it was asked at.
fn verdict(v: &host::VlmVerdict) -> wire::VlmVerdict {
    wire::VlmVerdict {
        question: v.question.clone(),
        asked_at: v.asked_at,
        done: v.done,
        confidence: v.confidence,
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
