//! Host bindings of each frozen interface version. Only 0.1.0 exists; when 0.2.0 lands, it gets its
//! own module here and the older versions are adapted to the newest types (as Zed does for its
//! extension API).

/// `hymes:program@0.1.0`, world `memory-program`.
pub mod v0_1_0 {
    wasmtime::component::bindgen!({
        path: "../../wit/v0.1.0",
        world: "memory-program",
        additional_derives: [PartialEq, serde::Serialize, serde::Deserialize],
    });
}
