//! Workspace-level integration tests, one module per area (one binary, as wasmtime does).

// Test code: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

mod arena_programs;
mod episode_loop;
mod hostile;
mod programs;
mod sandbox;
mod versions;
