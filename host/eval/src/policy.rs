//! Which motor policy an evaluation runs and how reports name it.

use std::path::Path;

use hymes_loop::record::Identity;
use hymes_policy::PolicySource;

use crate::EvalError;

/// The motor policy every task runs by default: the single committed arena policy
/// (`host/policy/assets/arena-policy`, one checkpoint for the platform as the paper's); `chosen`
/// overrides it with a folder or a velocity server's `ws://` address.
pub fn policy_for(chosen: Option<&Path>) -> PolicySource {
    match chosen {
        None => PolicySource::Folder(hymes_policy::arena_policy_dir()),
        Some(p) => match p.to_str() {
            Some(s) => PolicySource::parse(s),
            None => PolicySource::Folder(p.to_path_buf()),
        },
    }
}

/// A policy's name and digest: for a folder, the sha256 of its manifest (which pins every
/// graph's digest; a remote folder's names its server); for a server's address, of the address.
pub fn policy_identity(source: &PolicySource) -> Result<Identity, EvalError> {
    let dir = match source {
        PolicySource::Url(url) => {
            return Ok(Identity {
                name: format!("remote {url}"),
                digest: hymes_policy::policy::sha256_hex(url.as_bytes()),
            });
        }
        PolicySource::Folder(dir) => dir,
    };
    let failed = |e: &dyn std::fmt::Display| EvalError::Policy {
        policy: dir.display().to_string(),
        message: e.to_string(),
    };
    if let Some(remote) = hymes_policy::motor::RemoteManifest::load(dir).map_err(|e| failed(&e))? {
        let text = toml::to_string(&remote).unwrap_or_default();
        return Ok(Identity {
            name: remote.name.clone(),
            digest: hymes_policy::policy::sha256_hex(text.as_bytes()),
        });
    }
    let manifest = hymes_policy::Manifest::load(dir).map_err(|e| failed(&e))?;
    Ok(Identity {
        name: manifest.name.clone(),
        digest: hymes_policy::policy::sha256_hex(manifest.to_toml().as_bytes()),
    })
}
