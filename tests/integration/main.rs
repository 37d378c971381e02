//! Workspace-level integration tests, one module per area (one binary, as wasmtime does).

mod hostile;
mod sandbox;
