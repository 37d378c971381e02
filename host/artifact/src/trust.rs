//! The trust policy: a set of public keys, and the interface versions the host runs. An artifact
//! is admitted only when a signature by one of those keys verifies over its current digest and
//! its manifest names a supported interface; this is decided from the bytes alone, before
//! anything is compiled.
//!
//! The order of the checks is the order of the refusals a user can get: malformed top level,
//! unsigned, tampered (no signature verifies), untrusted (valid, but by no trusted key), then the
//! manifest (only parsed once it is known to be signed) and its interface version.

use std::collections::BTreeMap;
use std::path::Path;

use hymes_runtime::{SUPPORTED, Version};

use crate::sections::Layout;
use crate::signature::parse_list;
use crate::{ArtifactError, Digest, KeyError, Manifest, PublicKey, TrustError, check_interface};

/// Trusted keys by key id, and the supported interface versions.
#[derive(Debug, Clone)]
pub struct TrustPolicy {
    keys: BTreeMap<String, PublicKey>,
    supported: Vec<Version>,
}

/// What a trust check established.
#[derive(Debug, Clone, PartialEq)]
pub struct Verified {
    /// The content digest the signatures cover.
    pub digest: Digest,
    /// The (signed) manifest.
    pub manifest: Manifest,
    /// Key ids of the trusted keys whose signatures verify, sorted.
    pub signed_by: Vec<String>,
}

impl TrustPolicy {
    /// A policy trusting these keys, for this host's [`SUPPORTED`] interface versions.
    pub fn new(keys: impl IntoIterator<Item = PublicKey>) -> TrustPolicy {
        TrustPolicy {
            keys: keys.into_iter().map(|k| (k.key_id(), k)).collect(),
            supported: SUPPORTED.to_vec(),
        }
    }

    /// Every `*.pub` file in `dir` (other files are ignored); a directory without one is an error.
    pub fn from_dir(dir: &Path) -> Result<TrustPolicy, KeyError> {
        let entries = std::fs::read_dir(dir).map_err(|source| KeyError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let mut paths = Vec::new();
        for entry in entries {
            let entry = entry.map_err(|source| KeyError::Io {
                path: dir.to_path_buf(),
                source,
            })?;
            let path = entry.path();
            if path.extension().is_some_and(|e| e == "pub") {
                paths.push(path);
            }
        }
        if paths.is_empty() {
            return Err(KeyError::NoKeys {
                dir: dir.to_path_buf(),
            });
        }
        paths.sort();
        let keys = paths
            .iter()
            .map(|p| PublicKey::read(p))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(TrustPolicy::new(keys))
    }

    /// The same keys, for another list of supported interface versions (tests, future hosts).
    pub fn with_supported(mut self, supported: &[Version]) -> TrustPolicy {
        self.supported = supported.to_vec();
        self
    }

    /// Key ids of the trusted keys, sorted.
    pub fn key_ids(&self) -> Vec<&str> {
        self.keys.keys().map(String::as_str).collect()
    }

    /// Admit or refuse the artifact `bytes`.
    pub fn check(&self, bytes: &[u8]) -> Result<Verified, TrustError> {
        let layout = Layout::read(bytes)?;
        let Some((data, _)) = &layout.signatures else {
            return Err(TrustError::Unsigned);
        };
        let signatures = parse_list(data)?;
        if signatures.is_empty() {
            return Err(TrustError::Unsigned);
        }
        let digest = Digest::of_bytes(&layout.unsigned(bytes));
        let valid: Vec<_> = signatures.iter().filter(|s| s.verifies(&digest)).collect();
        if valid.is_empty() {
            return Err(TrustError::Tampered {
                count: signatures.len(),
                digest: digest.to_string(),
            });
        }
        let mut signed_by: Vec<String> = valid
            .iter()
            .filter(|s| {
                self.keys
                    .get(&s.key_id)
                    .is_some_and(|k| s.public().as_ref() == Some(k))
            })
            .map(|s| s.key_id.clone())
            .collect();
        if signed_by.is_empty() {
            let mut key_ids: Vec<String> = valid.iter().map(|s| s.key_id.clone()).collect();
            key_ids.sort();
            key_ids.dedup();
            return Err(TrustError::Untrusted { key_ids });
        }
        signed_by.sort();
        signed_by.dedup();
        let Some((manifest, _)) = &layout.manifest else {
            return Err(ArtifactError::NoManifest.into());
        };
        let manifest = Manifest::from_json(manifest)?;
        check_interface(manifest.interface, &self.supported)?;
        // The signed manifest speaks for the component only if they name the same version.
        let exported = match layout.program_exports.as_slice() {
            [one] => one.to_string(),
            [] => "nothing (no hymes:program/program export)".to_string(),
            many => many.join(" and "),
        };
        if exported != manifest.interface.to_string() {
            return Err(ArtifactError::InterfaceMismatch {
                manifest: manifest.interface.to_string(),
                component: exported,
            }
            .into());
        }
        Ok(Verified {
            digest,
            manifest,
            signed_by,
        })
    }
}
