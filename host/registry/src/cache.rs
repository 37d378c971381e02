//! The local content-addressed cache that `--program oci://...` pulls through: every file is named
//! by the sha256 of its contents (`manifests/sha256/<hex>`, `blobs/sha256/<hex>`) and is hashed
//! again when read, so a corrupted or edited entry is dropped and fetched anew, never used. A
//! reference pinned by digest is served from the cache without asking the registry; a tag is
//! always resolved by the registry (tags move), then only missing blobs are fetched.

use std::path::{Path, PathBuf};

use hymes_artifact::Digest;

use crate::client::{Client, Options, Resolved};
use crate::layout::OciManifest;
use crate::{Reference, RegistryError};

/// A cache directory.
#[derive(Debug, Clone)]
pub struct Cache {
    dir: PathBuf,
}

/// An artifact pulled from a registry (or the cache), checked against its digests. Its trust is
/// not decided here: see `hymes_artifact::TrustPolicy`.
#[derive(Debug, Clone)]
pub struct Pulled {
    /// The reference as asked, pinned to the manifest digest it resolved to.
    pub reference: Reference,
    /// The OCI manifest's digest.
    pub manifest_digest: Digest,
    /// The OCI manifest (annotations included).
    pub manifest: OciManifest,
    /// The artifact's bytes.
    pub bytes: Vec<u8>,
    /// Whether no request reached the registry.
    pub from_cache: bool,
}

impl Cache {
    pub fn new(dir: impl Into<PathBuf>) -> Cache {
        Cache { dir: dir.into() }
    }

    /// `oci/` in hymes's cache directory (the compiled-code cache's, which only touches its own
    /// `*.cwasm` entries): `$HYMES_CACHE_DIR/oci`, else `$XDG_CACHE_HOME/hymes/oci`, else
    /// `~/.cache/hymes/oci`.
    pub fn default_dir() -> Option<PathBuf> {
        let var = |name| {
            std::env::var_os(name)
                .filter(|v| !v.is_empty())
                .map(PathBuf::from)
        };
        if let Some(dir) = var("HYMES_CACHE_DIR") {
            return Some(dir.join("oci"));
        }
        var("XDG_CACHE_HOME")
            .filter(|d| d.is_absolute())
            .or_else(|| var("HOME").map(|h| h.join(".cache")))
            .map(|d| d.join("hymes/oci"))
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn path(&self, kind: &str, digest: &Digest) -> PathBuf {
        let text = digest.to_string();
        let hex = text.trim_start_matches("sha256:");
        self.dir.join(kind).join("sha256").join(hex)
    }

    /// The entry's bytes if present and intact (a damaged entry is removed).
    fn get(&self, kind: &str, digest: &Digest) -> Option<Vec<u8>> {
        let path = self.path(kind, digest);
        let bytes = std::fs::read(&path).ok()?;
        if Digest::of_bytes(&bytes) == *digest {
            Some(bytes)
        } else {
            let _ = std::fs::remove_file(&path);
            None
        }
    }

    /// Store bytes under their digest (write, then rename: readers never see half a file).
    fn put(&self, kind: &str, bytes: &[u8]) -> Result<(), RegistryError> {
        let path = self.path(kind, &Digest::of_bytes(bytes));
        let local = |e: std::io::Error| RegistryError::Local {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(local)?;
        }
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        std::fs::write(&tmp, bytes).map_err(local)?;
        std::fs::rename(&tmp, &path).map_err(local)
    }

    /// The cached artifact for a digest-pinned reference, if all of it is here.
    fn lookup(&self, reference: &Reference, options: &Options) -> Option<Pulled> {
        let digest = reference.digest?;
        let raw = self.get("manifests", &digest)?;
        let manifest = OciManifest::parse(&raw).ok()?;
        let layer = manifest.wasm_layer().ok()?;
        if layer.size > options.max_artifact_bytes {
            return None;
        }
        let bytes = self.get("blobs", &layer.digest.parse().ok()?)?;
        Some(Pulled {
            reference: reference.clone(),
            manifest_digest: digest,
            manifest,
            bytes,
            from_cache: true,
        })
    }
}

/// Pull `reference` through `cache` (or straight from the registry without one).
pub fn pull(
    reference: &Reference,
    options: &Options,
    cache: Option<&Cache>,
) -> Result<Pulled, RegistryError> {
    if let Some(pulled) = cache.and_then(|c| c.lookup(reference, options)) {
        return Ok(pulled);
    }
    let client = Client::new(reference, options)?;
    let resolved = client.resolve(reference)?;
    let bytes = match cache.and_then(|c| cached_layer(c, &resolved, options)) {
        Some(bytes) => bytes,
        None => client.fetch_layer(reference, &resolved)?,
    };
    if let Some(cache) = cache {
        cache.put("blobs", &bytes)?;
        cache.put("manifests", &resolved.raw)?;
    }
    Ok(Pulled {
        reference: reference.at_digest(resolved.digest),
        manifest_digest: resolved.digest,
        manifest: resolved.manifest,
        bytes,
        from_cache: false,
    })
}

fn cached_layer(cache: &Cache, resolved: &Resolved, options: &Options) -> Option<Vec<u8>> {
    let layer = resolved.manifest.wasm_layer().ok()?;
    if layer.size > options.max_artifact_bytes {
        return None;
    }
    cache.get("blobs", &layer.digest.parse().ok()?)
}
