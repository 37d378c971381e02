//! The host's checks on program output, reachable without a program, for the fuzz targets
//! (`fuzz/`). Not an API: hidden from the docs, and free to change with the checks.
//!
//! Each function runs exactly what a call's result goes through in the sandbox: [`memory`] what
//! `init` and a 0.1.0 `update` return, [`constraint`] what `select` returns, [`judgment`] what
//! `verify` returns, [`reward`] a program reward, and [`patch`] an `update`'s patch (0.2.0 and
//! newer) applied to a memory.

use crate::types::{Constraint, Judgment, Keypoint, Memory, MemoryPatch, RewardValue};
use crate::validate::Check;
use crate::{Limits, ProgramError};

/// An `update`'s patch (0.2.0 and newer), in the host's types.
pub type Patch = MemoryPatch;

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

/// An `update`'s patch applied to `memory` (unchanged on an error).
pub fn patch(limits: &Limits, memory: &mut Memory, patch: Patch) -> Result<(), ProgramError> {
    crate::program::apply_patch(&Check::new("update", limits), memory, patch)
}
