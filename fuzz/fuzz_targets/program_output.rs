//! What a program returns, through the host's checks (hymes_runtime's hidden `fuzzing` entry):
//! memories, constraints, judgments, rewards, and 0.2.0 patches applied to a memory.
//!
//! The values are the host's own WIT types decoded from the fuzz bytes with postcard (serde; the
//! types derive it). Why postcard rather than `arbitrary` on a mirror of every WIT type: the types
//! stay the real ones as the WIT changes (no mirror to keep in step), postcard's dense varint
//! encoding makes nearly every byte string some value (lengths, enum cases and raw f64 bits, so
//! NaN, infinities and 1e308 come easily), and seed inputs are real values serialized.
//!
//! Never a panic, and two properties: a patch that fails leaves the memory as it was, and a patch
//! applied to a memory that passes the checks makes a memory that passes them too.
#![no_main]

use hymes_runtime::Limits;
use hymes_runtime::fuzzing::{self, Patch};
use hymes_runtime::types::{Constraint, Judgment, Keypoint, Memory, RewardValue};
use libfuzzer_sys::fuzz_target;

#[derive(Debug, serde::Deserialize)]
enum Input {
    Memory(Memory),
    Constraint(Constraint, Option<Vec<Keypoint>>),
    Judgment(Judgment),
    Reward(RewardValue, u16),
    Patch(Memory, Patch),
}

/// The default caps, or small ones the fuzzer reaches easily.
fn limits(small: bool) -> Limits {
    if small {
        Limits {
            max_list_len: 8,
            max_string_len: 16,
            max_value_bytes: 4096,
            ..Limits::default()
        }
    } else {
        Limits::default()
    }
}

/// `memory`'s exact bits: its postcard encoding (every f64 as its raw bits).
fn bits(memory: &Memory) -> Vec<u8> {
    postcard::to_allocvec(memory).expect("a memory always serializes")
}

fuzz_target!(|bytes: &[u8]| {
    let Some((&flags, rest)) = bytes.split_first() else {
        return;
    };
    let Ok(input) = postcard::from_bytes::<Input>(rest) else {
        return;
    };
    let limits = limits(flags & 1 == 1);
    match input {
        Input::Memory(m) => {
            let _ = fuzzing::memory(&limits, &m);
        }
        Input::Constraint(c, keypoints) => {
            let _ = fuzzing::constraint(&limits, &c, keypoints.as_deref());
        }
        Input::Judgment(j) => {
            let _ = fuzzing::judgment(&limits, &j);
        }
        Input::Reward(r, steps) => {
            let _ = fuzzing::reward(&limits, &r, usize::from(steps));
        }
        Input::Patch(start, patch) => {
            let valid = fuzzing::memory(&limits, &start).is_ok();
            let mut memory = start.clone();
            match fuzzing::patch(&limits, &mut memory, patch) {
                // Compared bit for bit (as postcard writes them): a NaN the memory held is not
                // equal to itself under `==`, and it is no change.
                Err(_) => assert_eq!(
                    bits(&memory),
                    bits(&start),
                    "a refused patch changes nothing"
                ),
                Ok(()) if valid => {
                    if let Err(e) = fuzzing::memory(&limits, &memory) {
                        panic!("a patch of a valid memory made an invalid one: {e}");
                    }
                }
                Ok(()) => {}
            }
        }
    }
});
