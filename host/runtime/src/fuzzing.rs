//! The host's checks on program output, reachable without a program, for the fuzz targets
//! (`fuzz/`). Not an API: hidden from the docs, and free to change with the checks.
//!
//! Each function runs exactly what a call's result goes through in the sandbox: [`memory`] what
//! `init` and a 0.1.0 `update` return, [`constraint`] what `select` returns, [`judgment`] what
//! `verify` returns, [`reward`] a program reward, and [`patch`] a 0.2.0 `update`'s patch applied
//! to a memory.

use crate::bindings::Conv;
use crate::bindings::v0_2_0::hymes::program::types as v2;
use crate::types::{
    Binding, Constraint, Counter, Judgment, Keypoint, Latch, Memory, RewardValue, Stage,
};
use crate::validate::Check;
use crate::{Limits, ProgramError};

/// A 0.2.0 memory patch in the host's types (the 0.2.0 types have no serde), converted to
/// 0.2.0's at the call as the sandbox converts values at its boundary.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Patch {
    pub active: u32,
    pub plan: Option<Vec<Stage>>,
    pub bindings: Option<Vec<Binding>>,
    pub counters: Option<Vec<Counter>>,
    pub latches: Option<Vec<Latch>>,
}

/// The checks on a memory `init` or `update` returned.
pub fn memory(limits: &Limits, m: &Memory) -> Result<(), ProgramError> {
    Check::new("update", limits).memory(m)
}

/// The checks on a constraint `select` returned; with `keypoints`, its targets must name them.
pub fn constraint(
    limits: &Limits,
    c: &Constraint,
    keypoints: Option<&[Keypoint]>,
) -> Result<(), ProgramError> {
    Check::new("select", limits).constraint(c, "constraint", keypoints)
}

/// The checks on a judgment `verify` returned.
pub fn judgment(limits: &Limits, j: &Judgment) -> Result<(), ProgramError> {
    Check::new("verify", limits).judgment(j)
}

/// The checks on a program reward over a `steps`-step trajectory.
pub fn reward(limits: &Limits, r: &RewardValue, steps: usize) -> Result<(), ProgramError> {
    Check::new("reward", limits).reward(r, steps)
}

/// A 0.2.0 `update`'s patch applied to `memory` (unchanged on an error).
pub fn patch(limits: &Limits, memory: &mut Memory, patch: Patch) -> Result<(), ProgramError> {
    let patch = v2::MemoryPatch {
        active: patch.active,
        plan: patch.plan.conv(),
        bindings: patch.bindings.conv(),
        counters: patch.counters.conv(),
        latches: patch.latches.conv(),
    };
    crate::program::apply_patch(&Check::new("update", limits), memory, patch)
}
