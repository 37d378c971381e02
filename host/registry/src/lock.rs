//! A lock file pins tags to manifest digests, like Cargo.lock pins versions: `hymes pull --lock
//! FILE` records what a tag resolved to, and `--locked FILE` refuses a tag that now resolves to
//! another digest (or that the file does not hold). TOML, one entry per reference:
//!
//! ```toml
//! [programs]
//! "oci://registry.lab-a.example/hymes/counting:1.0.0" = "sha256:4f2c..."
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use hymes_artifact::Digest;
use serde::{Deserialize, Serialize};

use crate::{Reference, RegistryError};

/// A lock file's entries.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lock {
    #[serde(default)]
    programs: BTreeMap<String, Digest>,
}

impl Lock {
    /// Read `path`; a missing file is an empty lock.
    pub fn read(path: &Path) -> Result<Lock, RegistryError> {
        let text = match std::fs::read_to_string(path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Lock::default()),
            Err(e) => return Err(local(path, e.to_string())),
        };
        toml::from_str(&text).map_err(|e| local(path, format!("not a lock file: {e}")))
    }

    /// Write to `path`.
    pub fn write(&self, path: &Path) -> Result<(), RegistryError> {
        let text = toml::to_string(self).map_err(|e| local(path, e.to_string()))?;
        std::fs::write(path, text).map_err(|e| local(path, e.to_string()))
    }

    /// The digest locked for a reference (its tag; a digest-pinned reference locks itself).
    pub fn get(&self, reference: &Reference) -> Option<Digest> {
        self.programs.get(&key(reference)).copied()
    }

    /// Record what a reference resolved to.
    pub fn record(&mut self, reference: &Reference, digest: Digest) {
        self.programs.insert(key(reference), digest);
    }

    /// `--locked`: the reference must be in the lock with exactly this digest.
    pub fn check(
        &self,
        reference: &Reference,
        digest: Digest,
        path: &Path,
    ) -> Result<(), RegistryError> {
        let locked = |reason: String| RegistryError::Locked {
            reference: key(reference),
            path: path.display().to_string(),
            reason,
        };
        match self.get(reference) {
            Some(d) if d == digest => Ok(()),
            Some(d) => Err(locked(format!(
                "resolves to {digest}, but the lock file pins {d}"
            ))),
            None => Err(locked(format!(
                "not in the lock file (it resolved to {digest}; `hymes pull --lock` records it)"
            ))),
        }
    }
}

/// The lock key: the reference without its digest.
fn key(reference: &Reference) -> String {
    Reference {
        digest: None,
        ..reference.clone()
    }
    .to_string()
}

fn local(path: &Path, reason: String) -> RegistryError {
    RegistryError::Local {
        path: PathBuf::from(path).display().to_string(),
        reason,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locks_a_tag_to_its_digest() {
        let dir = std::env::temp_dir().join(format!("hymes-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("hymes.lock");
        let r: Reference = "oci://127.0.0.1:5000/lab/p:1.0.0".parse().unwrap();
        let (a, b) = (Digest::of_bytes(b"a"), Digest::of_bytes(b"b"));
        let e = Lock::read(&path)
            .unwrap()
            .check(&r, a, &path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not in the lock file"), "{e}");
        let mut lock = Lock::default();
        lock.record(&r.at_digest(a), a);
        lock.write(&path).unwrap();
        let lock = Lock::read(&path).unwrap();
        lock.check(&r, a, &path).unwrap();
        let e = lock.check(&r, b, &path).unwrap_err().to_string();
        assert!(e.contains("the lock file pins"), "{e}");
        std::fs::write(&path, "programs = 3").unwrap();
        let e = Lock::read(&path).unwrap_err().to_string();
        assert!(e.contains("not a lock file"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
