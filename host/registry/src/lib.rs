//! # hymes-registry: programs shipped between labs through OCI registries
//!
//! A signed artifact (see `hymes-artifact`) is pushed as a wasm OCI artifact (the layout of the
//! CNCF wasm OCI spec that `oci-wasm`, wkg, Spin and wasmCloud use) to any registry that speaks the
//! OCI distribution API (GHCR, Harbor, Zot, Docker's distribution), and pulled back by tag or
//! digest:
//!
//! ```text
//! lab A: hymes push prog.signed.wasm oci://registry.lab-a/hymes/prog     (tag = manifest version)
//! lab B: hymes run --program oci://registry.lab-a/hymes/prog:1.0.0 --trust keys-of-lab-a/
//! ```
//!
//! Nothing pulled is believed: the manifest must hash to the digest that was asked for, the one
//! component layer's declared size must be within the limit before it is fetched, and its bytes
//! must hash to its descriptor's digest. Deciding whether to *run* it is the trust policy's job
//! (signatures by a trusted key, a supported interface), applied by the caller to
//! [`Pulled::bytes`] exactly as to a file.
//!
//! | module | what |
//! |---|---|
//! | `reference` | `oci://<registry>/<repository>[:<tag>][@sha256:<hex>]` |
//! | `layout` | media types, the OCI manifest and config, annotations |
//! | `client` | the distribution API endpoints, auth challenges, bounded reads |
//! | `credentials` | docker's config file and `HYMES_REGISTRY_*` variables |
//! | `cache` | the content-addressed local cache pulls go through |
//! | `lock` | lock files pinning tags to digests |
//! | `lineage` | walking parent digests through a repository |

mod cache;
mod client;
mod credentials;
mod error;
mod layout;
mod lineage;
mod lock;
mod reference;

pub use cache::{Cache, Pulled, pull};
pub use client::{Client, MAX_ARTIFACT_BYTES, MAX_MANIFEST_BYTES, Options, Pushed, Resolved};
pub use credentials::{Credentials, from_docker_config};
pub use error::{ReferenceError, RegistryError};
pub use layout::{
    ARTIFACT_DIGEST, CONFIG_MEDIA_TYPE, Descriptor, INTERFACE, LAYER_MEDIA_TYPE,
    MANIFEST_MEDIA_TYPE, OciManifest, PARENT, TITLE, VERSION, WasmConfig, blob_digest,
};
pub use lineage::{Generation, Lineage, MAX_GENERATIONS, lineage};
pub use lock::Lock;
pub use reference::{Reference, SCHEME};
