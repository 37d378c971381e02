//! `hymes:program@0.3.0`, world `memory-program`: as 0.2.0 (what changed travels in `sync`,
//! keypoints as unnamed `sighting` records, `update` returns a patch), and a VLM answer says the
//! step it was asked at.

use wasmtime::Store;

use super::{Answer, Conv, Guest, Held, Next};
use crate::guest_state::GuestState;
use crate::types::{self as host, Constraint, Evidence, Judgment, Memory, Observation};

wasmtime::component::bindgen!({
    path: "../../wit/v0.3.0",
    world: "memory-program",
    additional_derives: [PartialEq],
});

use hymes::program::types as wire;

super::linked!();
super::sightings!();
super::patched!();
super::conv::shared!(wire <-> host);

super::conv::down! { wire <- host: VlmVerdict { question, asked_at, done, confidence } }

/// A VLM answer as 0.3.0 carries it: with the step it was asked at.
fn verdict(v: &host::VlmVerdict) -> wire::VlmVerdict {
    v.clone().conv()
}
