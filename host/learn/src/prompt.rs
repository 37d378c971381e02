//! The request the agent reads (`PROMPT.md`, and on its standard input).

use std::fmt::Write as _;

use crate::learner::Settings;
use crate::state::Kept;
use crate::workspace::Language;

/// The prompt of `round`: what to do, the rules, how the edit is judged, then the digest.
pub fn prompt(
    settings: &Settings,
    language: Language,
    current: &Kept,
    round: u32,
    digest: &str,
) -> String {
    let o = current.evaluation.overall();
    let (what, build, sources) = match language {
        Language::Rust => (
            "a Rust crate (src/) built for wasm32-wasip2 against hymes-sdk",
            "`cargo build --release --target wasm32-wasip2`",
            "the program's sources (src/); keep Cargo.toml's dependencies as they are",
        ),
        Language::Python => (
            "a Python program (app.py and the modules beside it) built with componentize-py \
             against the Python hymes_sdk",
            "`hymes build` (componentize-py; pure Python only, no native extensions)",
            "the program's Python files in this folder",
        ),
    };
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# Revise this hymes memory program (round {round})\n\n\
         This folder is a hymes memory program: {what} (its docs: SDK.md). The host runs it \
         in a sandbox at every control step of a robot's episode: `init` makes the memory (a plan of stages, bindings, \
         counters, latches), `select` picks the active stage's constraint that steers the \
         motor policy, `verify` judges whether the stage is complete from the evidence \
         (proprioception, perception's keypoints, a VLM verdict), and `update` revises the \
         memory after the k-of-w vote.\n\n\
         It scored TSR {:.3}, CSR {:.3} over {} episode(s) on development seeds. DIGEST.md \
         (below) says how its failed episodes went. Edit the program's files in place so \
         that more episodes succeed.\n",
        o.tsr, o.csr, o.episodes
    );
    let _ = writeln!(
        out,
        "## How the edit is judged\n\n\
         - It is built with {build} within {:.0} s.\n\
         - It is validated (hymes-eval, as `hymes validate` does) on the same development \
           seeds against the current program, and kept only if it loads, hits no trap or \
           limit (fuel, memory, time) in any episode, gives the same result when an episode is \
           run again (determinism), and its TSR is at least the current {:.3} + {:.3}.\n\
         - You have {:.0} s. Change only {sources}.\n",
        settings.build_timeout.as_secs_f64(),
        o.tsr,
        settings.margin,
        settings.agent_timeout.as_secs_f64()
    );
    let _ = writeln!(
        out,
        "## Rules\n\n\
         - The program knows only what a robot could know: its inputs (the instruction, \
           proprioception, what perception reports, VLM verdicts). No seed, no simulator \
           constant, nothing hidden.\n\
         - Thresholds come from knowledge of the robot and the task, with a comment saying \
           where each value comes from.\n"
    );
    out.push_str(digest);
    out
}
