//! What can go wrong: with the artifact's bytes ([`ArtifactError`]), with a key file
//! ([`KeyError`]), and with admitting an artifact under a trust policy ([`TrustError`]). Each
//! `Display` is one line a user can act on.

use std::path::PathBuf;

use hymes_runtime::ProgramError;

/// The bytes are not a well-formed artifact, or a manifest is not acceptable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArtifactError {
    /// No `\0asm` magic: not WebAssembly at all.
    #[error("not a WebAssembly file (no \\0asm header)")]
    NotWasm,
    /// A core module, not a component.
    #[error("a core WebAssembly module, not a component; build programs for wasm32-wasip2")]
    NotComponent,
    /// The file ends inside the header or a section.
    #[error("truncated: the file ends inside the section starting at byte {offset}")]
    Truncated { offset: usize },
    /// The binary cannot be read at the top level.
    #[error("malformed WebAssembly at byte {offset}: {reason}")]
    Malformed { offset: usize, reason: String },
    /// One of our sections appears twice.
    #[error("duplicate `{name}` sections: an artifact has at most one")]
    DuplicateSection { name: String },
    /// The component carries no `hymes:manifest` section.
    #[error("no `hymes:manifest` section: not a packed artifact (`hymes pack` makes one)")]
    NoManifest,
    /// The manifest section is not the JSON of a manifest.
    #[error("the `hymes:manifest` section is not a manifest: {reason}")]
    ManifestNotJson { reason: String },
    /// The input manifest file is not the TOML of a manifest.
    #[error("the manifest is not valid TOML for a manifest: {reason}")]
    ManifestNotToml { reason: String },
    /// A manifest field has a value we refuse.
    #[error("manifest field `{field}`: {reason}")]
    InvalidManifest { field: &'static str, reason: String },
    /// The signature section is not the JSON list of signatures.
    #[error("the `hymes:signatures` section is not a signature list: {reason}")]
    SignaturesNotJson { reason: String },
    /// The manifest names another interface version than the component exports.
    #[error(
        "interface mismatch: the manifest says hymes:program@{manifest}, the component exports \
         hymes:program@{component}"
    )]
    InterfaceMismatch { manifest: String, component: String },
    /// The sandbox refuses the component itself (it must load to be packed).
    #[error("the component does not load: {0}")]
    Component(#[from] ProgramError),
}

/// A key file cannot be read, written or understood.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// Reading or writing the file failed.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The file's text is not a key of the expected kind.
    #[error("{}: {reason}", path.display())]
    Format { path: PathBuf, reason: String },
    /// The text is not a key of the expected kind (no file involved).
    #[error("not a key: {reason}")]
    Text { reason: String },
    /// A secret key file others can read: anyone on the machine could sign as its owner.
    #[error(
        "{}: the secret key is readable by others (mode {mode:03o}); make it private: chmod 600 {}",
        path.display(),
        path.display()
    )]
    Exposed { path: PathBuf, mode: u32 },
    /// The operating system gave no entropy for a new key.
    #[error("no entropy for a new key: {reason}")]
    Entropy { reason: String },
    /// A trust directory with no public key in it trusts nobody: surely a mistake.
    #[error("{}: no public keys (*.pub) in the trust directory", dir.display())]
    NoKeys { dir: PathBuf },
}

/// An artifact refused by a trust policy, before anything of it is compiled.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrustError {
    /// The bytes are not a well-formed artifact.
    #[error("malformed: {0}")]
    Malformed(#[from] ArtifactError),
    /// No signature at all.
    #[error("unsigned: the artifact carries no signature (`hymes sign` adds one)")]
    Unsigned,
    /// Signatures are there but none verifies over the artifact's current bytes.
    #[error(
        "tampered: none of the {count} signature(s) verifies over the current digest {digest} \
         (the artifact changed after signing, or a signature was forged)"
    )]
    Tampered { count: usize, digest: String },
    /// Valid signatures, but by no key the policy trusts.
    #[error("untrusted: signed only by key(s) {} that the trust policy does not hold", .key_ids.join(", "))]
    Untrusted { key_ids: Vec<String> },
    /// Signed and trusted, but for an interface version this host does not run.
    #[error("unsupported interface: {0}")]
    Interface(#[from] crate::InterfaceError),
}

impl TrustError {
    /// A short machine-readable kind, stable across versions (for reports and JUnit).
    pub fn kind(&self) -> &'static str {
        match self {
            TrustError::Malformed(_) => "malformed",
            TrustError::Unsigned => "unsigned",
            TrustError::Tampered { .. } => "tampered",
            TrustError::Untrusted { .. } => "untrusted",
            TrustError::Interface(_) => "interface",
        }
    }
}
