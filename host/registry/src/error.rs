//! What can go wrong talking to a registry. Each `Display` is one line naming the reference (or
//! registry) and what is wrong; credentials never appear in one.

/// A reference that is not `oci://<registry>/<repository>[:<tag>][@sha256:<hex>]`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReferenceError {
    /// No `scheme://` at all.
    #[error("{text:?}: no scheme; a registry reference is oci://<registry>/<repository>:<tag>")]
    NoScheme { text: String },
    /// Another scheme than `oci`.
    #[error("{text:?}: unknown scheme `{scheme}`; a registry reference starts with oci://")]
    Scheme { text: String, scheme: String },
    /// The registry, repository or tag part is malformed.
    #[error("{text:?}: {reason}")]
    Syntax { text: String, reason: String },
    /// The part after `@` is not a sha256 digest.
    #[error("{text:?}: bad digest: {reason}")]
    Digest { text: String, reason: String },
}

/// A push, pull or lookup that failed.
#[derive(Debug, thiserror::Error)]
pub enum RegistryError {
    /// The reference itself is malformed.
    #[error(transparent)]
    Reference(#[from] ReferenceError),
    /// A pull needs a tag or a digest.
    #[error("{reference}: no tag or digest to pull (add :<tag> or @sha256:<hex>)")]
    NoTagOrDigest { reference: String },
    /// The registry cannot be reached at all.
    #[error("{registry}: registry unreachable: {reason}")]
    Unreachable { registry: String, reason: String },
    /// The tag or digest is not in the repository.
    #[error("{reference}: {what} not found in the registry")]
    NotFound { reference: String, what: String },
    /// The registry refused our credentials (or asked for some we do not have).
    #[error("{registry}: authentication failed ({status}) for {what}: {reason}")]
    Auth {
        registry: String,
        status: u16,
        what: String,
        reason: String,
    },
    /// Any other HTTP error status.
    #[error("{registry}: {what}: HTTP {status}{}", body_line(.body))]
    Http {
        registry: String,
        what: String,
        status: u16,
        body: String,
    },
    /// The registry answered something that is not what the protocol says.
    #[error("{registry}: {what}: not a valid answer: {reason}")]
    Garbage {
        registry: String,
        what: String,
        reason: String,
    },
    /// A descriptor (or the bytes sent) larger than the limit: refused before it is fetched.
    #[error("{reference}: {what} is {size} bytes, over the limit of {limit} bytes; not fetched")]
    TooLarge {
        reference: String,
        what: String,
        size: u64,
        limit: u64,
    },
    /// The bytes fetched do not hash to the digest that names them (tampered storage or transit).
    #[error(
        "{reference}: {what} does not match its digest: expected {expected}, got {actual} \
         (tampered in the registry or in transit)"
    )]
    DigestMismatch {
        reference: String,
        what: String,
        expected: String,
        actual: String,
    },
    /// A manifest that is not a hymes (wasm OCI) artifact.
    #[error("{reference}: not a wasm OCI artifact: {reason}")]
    NotAnArtifact { reference: String, reason: String },
    /// The local file to push is not a packed artifact.
    #[error("not a packed artifact: {0}")]
    Artifact(#[from] hymes_artifact::ArtifactError),
    /// The docker config file or credential variables cannot be used.
    #[error("credentials: {reason}")]
    Credentials { reason: String },
    /// The local cache or lock file cannot be read or written.
    #[error("{path}: {reason}")]
    Local { path: String, reason: String },
    /// `--locked`: the reference's digest is not the one the lock file holds.
    #[error("{reference}: {reason} (lock file {path})")]
    Locked {
        reference: String,
        path: String,
        reason: String,
    },
}

/// The first line of what a peer (a registry, a credential helper) said, without control
/// characters, at most 200 of them: safe to print.
pub(crate) fn first_line(text: &str) -> String {
    text.lines()
        .next()
        .unwrap_or("")
        .chars()
        .filter(|c| !c.is_control())
        .take(200)
        .collect()
}

fn body_line(body: &str) -> String {
    let line = first_line(body);
    if line.is_empty() {
        String::new()
    } else {
        format!(": {line}")
    }
}
