//! # hymes-sdk: write a memory program in a page
//!
//! A hymes program is the paper's P = (C, V, U): it picks a differentiable constraint for the
//! active stage (`select`), judges whether that stage is complete (`verify`) and updates the
//! symbolic memory (`update`). The host owns the memory and the robot; the program is a pure
//! function compiled to a WebAssembly component (`hymes build <crate dir> -o program.wasm`) and run in
//! a sandbox with no files, sockets, clocks or entropy.
//!
//! This crate gives a program author:
//! - the generated bindings of `hymes:program@0.3.0` and their types ([`Stage`], [`Constraint`],
//!   ...), with [`Memory`], [`Observation`] and [`Evidence`] put back together whole (the interface
//!   sends only what changed; the SDK keeps the rest);
//! - the [`Program`] trait with sensible defaults and the [`export_program!`] macro;
//! - a plan builder ([`stage`], [`Memory::new`]), memory accessors by name ([`Memory::counter`],
//!   [`Memory::latch`], [`Memory::binding`], ...), constraint constructors ([`reach`], [`via`],
//!   [`keep_above`], [`avoid`], [`gripper`]), proprioceptive checks and the k-of-w vote ([`vote`]);
//! - small text helpers for reading counts from an instruction or a cue ([`parse_count`]) and
//!   for cutting an instruction into its parts ([`between`], [`split_list`], [`mentions`]);
//! - scene helpers ([`Observation::position`], [`Vec3::raised`], [`nearest`]), last-seen
//!   bindings ([`Memory::remember_position`], [`Memory::locate`]) and re-arming latches
//!   ([`Memory::armed`], [`Memory::disarm`], [`Memory::rearm_when`]);
//! - honest perception (an item exists only once seen, positions are noisy): averaged positions of
//!   fixtures and resting objects ([`Memory::track_fixture`], [`Memory::track_resting`]) and the
//!   search pose over a container's opening ([`over_opening`]);
//! - the stage vocabulary of tabletop memory tasks ([`Skill`]: "pick butter", "place butter in
//!   plate 2", "pour 1", ...), a stage builder for it ([`skill_stage`]), the steering term the arena
//!   policy follows ([`reach_above`]) and evidence rules ([`holding`], [`released_in`],
//!   [`resting_near`], [`pressed`], [`tipped`], [`travel`], [`let_go_elsewhere`]).
//!
//! ## A complete program
//!
//! Press a button as many times as the instruction says, counting presses in memory:
//!
//! ```
//! use hymes_sdk::*;
//!
//! struct PressN;
//!
//! impl Program for PressN {
//!     fn init(instruction: String, _obs: Observation) -> Result<Memory, String> {
//!         let n = parse_count(&instruction).ok_or("no count in the instruction")?;
//!         let press = stage("press", "press the button")
//!             .steer(reach("button").last())
//!             .check(ee_below(0.03))
//!             .ask("Is the button pressed down?");
//!         let mut memory = Memory::new((0..n).map(|_| press.clone()));
//!         memory.set_counter("target", i64::from(n));
//!         Ok(memory)
//!     }
//!
//!     fn update(memory: &mut Memory, event: bool, _obs: Observation) -> Result<(), String> {
//!         if event {
//!             memory.increment("presses");
//!             memory.advance();
//!         }
//!         Ok(())
//!     }
//! }
//!
//! export_program!(PressN);
//! # fn main() {}
//! ```
//!
//! `select` defaults to the active stage's constraint, `verify` to the stage's verification rule
//! (its proprioceptive checks OR the VLM's verdict, paper eq. 10) and `reward` to "none supplied".

/// The program's allocator: every string and list the host sends is an allocation in the guest,
/// so allocation speed is call latency.
#[cfg(all(not(target_feature = "atomics"), target_family = "wasm"))]
#[global_allocator]
static ALLOCATOR: talc::wasm::WasmDynamicTalc = talc::wasm::new_wasm_dynamic_allocator();

pub mod bindings;
mod constraint;
#[doc(hidden)]
pub mod glue;
mod log;
mod memory;
mod perception;
mod plan;
mod program;
mod scene;
mod skills;
mod text;
mod types;
mod verify;

pub use bindings::hymes::program::host::Level;
pub use bindings::hymes::program::types::{
    Binding, Chunk, Constraint, Counter, GripperState, Judgment, Latch, Proprio, ProprioCheck,
    RewardValue, Sphere, Stage, StepRange, Steps, Target, Term, TermKind, Trajectory, Value, Vec3,
    Verification, Via, VlmVerdict,
};
pub use constraint::{avoid, gripper, keep_above, reach, vec3, via};
pub use log::{debug, error, info, warn};
pub use memory::SEEN_PREFIX;
pub use perception::{FIXTURE_PREFIX, FIXTURE_SAMPLES, over_opening};
pub use plan::{DEFAULT_K, DEFAULT_W, StageBuilder, stage};
pub use program::{__panic_hook, Program};
pub use scene::{WRIST_ROLL, nearest};
pub use skills::{
    BESIDE_M, GRIPPER_RELEASED, GRIPPER_SHUT, JAW_SHUT_AT, REST_STAGE, Skill, approach,
    approach_guarded, approach_weighted, holding, holding_rule, let_go_elsewhere, pressed,
    reach_above, released_at_rule, released_in, resting_near, skill_stage, steer_until_over,
    tipped, travel,
};
pub use text::{after, between, mentions, parse_count, split_list, strip_article};
pub use types::{Evidence, Keypoint, Memory, Name, Observation};
pub use verify::{
    CheckSource, check, ee_above, ee_below, ee_near, gripper_above, gripper_below, judge,
    judge_confident, judge_rule, judge_unless_seen, keypoint, rule_parts, source, vote,
};
