//! Bindings generated from `wit/v0.3.0` for the `program-with-reward` world.
//!
//! Program authors rarely need this module directly: [`crate::export_program!`] wires a
//! [`crate::Program`] to these exports, and the crate root re-exports the types.

// The generated code is the component ABI: it needs `unsafe` and predates some lints.
#![allow(
    unsafe_code,
    missing_debug_implementations,
    rust_2018_idioms,
    clippy::all
)]

wit_bindgen::generate!({
    path: "../wit/v0.3.0",
    world: "memory-program-with-reward",
    pub_export_macro: true,
    export_macro_name: "__export_world",
    default_bindings_module: "::hymes_sdk::bindings",
    additional_derives: [PartialEq],
});
