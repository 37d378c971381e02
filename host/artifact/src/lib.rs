//! # hymes-artifact: versioned, signed program artifacts
//!
//! Labs ship programs to each other, and a coding agent proposes hundreds of candidates; a robot
//! must only run a program whose identity and lineage were checked. An artifact is the program's
//! component `.wasm` itself, with two extra top-level custom sections, so any wasm tool (and the
//! sandbox) still reads it:
//!
//! | section | contents |
//! |---|---|
//! | `hymes:manifest` | the [`Manifest`] as JSON: name, semver version, interface version, tasks, build info, parent digest, lineage |
//! | `hymes:signatures` | a JSON list of [`Signature`]s `{key-id, public-key, signature}` (hex) |
//!
//! The content [`Digest`] is sha256 over the file with the `hymes:signatures` section cut out,
//! written `sha256:<hex>`; a signature is ed25519 over `"hymes-artifact-v1\0"` and the 32 digest
//! bytes. A [`TrustPolicy`] (a directory of public key files) admits an artifact only when a
//! trusted key's signature verifies over the current digest and its interface version is one the
//! host runs, and refuses it otherwise as unsigned, tampered, untrusted or unsupported.
//!
//! ```no_run
//! use hymes_artifact::{Manifest, SecretKey, TrustPolicy, pack, sign};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let manifest = Manifest::from_toml(&std::fs::read_to_string("m.toml")?)?;
//! let (artifact, _info) = pack(&std::fs::read("program.wasm")?, &manifest)?;
//! let key = SecretKey::generate()?;
//! let signed = sign(&artifact, &key)?;
//! let verified = TrustPolicy::new([key.public()]).check(&signed)?;
//! println!("{} signed by {:?}", verified.digest, verified.signed_by);
//! # Ok(()) }
//! ```
//!
//! ## The input manifest (`m.toml`)
//!
//! Keys are kebab-case; unknown keys are refused. Only `name`, `version` and `interface` are
//! required.
//!
#![doc = concat!("```toml\n", include_str!("../m.example.toml"), "```")]
//!
//! Sections are walked with `wasmparser` (top level only; nested modules and components are
//! stepped over whole) and written with `wasm-encoder`.

mod artifact;
mod digest;
mod error;
mod interface;
mod keys;
mod manifest;
mod sections;
mod signature;
mod trust;

pub use artifact::{Artifact, pack, pack_as_exported, sign};
pub use digest::Digest;
pub use error::{ArtifactError, KeyError, TrustError};
pub use interface::{InterfaceError, check_interface};
pub use keys::{PublicKey, SecretKey};
pub use manifest::{BuildInfo, Edit, MAX_MANIFEST_BYTES, Manifest};
pub use sections::{MANIFEST_SECTION, SIGNATURES_SECTION};
pub use signature::{MAX_SIGNATURES, SIGNING_DOMAIN, Signature};
pub use trust::{TrustPolicy, Verified};
