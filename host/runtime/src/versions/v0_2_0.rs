//! `hymes:program@0.2.0`, world `memory-program`: the instance keeps the memory, keypoint names
//! and instruction it was last sent, and the host sends what changed (`sync`); keypoints travel
//! without their names; `update` returns a patch.

use wasmtime::Store;

use super::{Answer, Conv, Guest, Held, Next};
use crate::guest_state::GuestState;
use crate::types::{self as host, Constraint, Evidence, Judgment, Memory, Observation};

wasmtime::component::bindgen!({
    path: "../../wit/v0.2.0",
    world: "memory-program",
    additional_derives: [PartialEq],
});

use hymes::program::types as wire;

super::linked!();
super::sightings!();
super::patched!();
super::conv::shared!(wire <-> host);
// 0.3.0 added `asked-at`.
super::conv::down! { wire <- host: VlmVerdict { question, done, confidence } }

/// A VLM answer without the step it was asked at (0.3.0 added it).
fn verdict(v: &host::VlmVerdict) -> wire::VlmVerdict {
    v.clone().conv()
}
