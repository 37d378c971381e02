//! Reading, packing and signing artifacts. Packing appends the manifest section to a component
//! that the sandbox accepts; signing replaces the signature section with one that holds one more
//! entry. Both leave every other byte where it was, so any wasm tool still reads the file.

use hymes_runtime::{Limits, ProgramInfo, Sandbox, Version};

use crate::sections::{Layout, MANIFEST_SECTION, SIGNATURES_SECTION, append_custom};
use crate::signature::{list_json, parse_list};
use crate::{ArtifactError, Digest, Manifest, SecretKey, Signature};

/// An artifact's parts, read from its bytes. Nothing here is verified: see [`crate::TrustPolicy`].
#[derive(Debug, Clone, PartialEq)]
pub struct Artifact {
    /// The content digest (signature section excluded).
    pub digest: Digest,
    /// The manifest, if the component was packed.
    pub manifest: Option<Manifest>,
    /// The signatures it carries, in order.
    pub signatures: Vec<Signature>,
}

impl Artifact {
    /// Read the sections of `bytes`; any malformed part is an error.
    pub fn read(bytes: &[u8]) -> Result<Artifact, ArtifactError> {
        let layout = Layout::read(bytes)?;
        let digest = Digest::of_bytes(&layout.unsigned(bytes));
        let manifest = match &layout.manifest {
            Some((data, _)) => Some(Manifest::from_json(data)?),
            None => None,
        };
        let signatures = match &layout.signatures {
            Some((data, _)) => parse_list(data)?,
            None => Vec::new(),
        };
        Ok(Artifact {
            digest,
            manifest,
            signatures,
        })
    }

    /// Each signature with whether it verifies over the current digest.
    pub fn checked_signatures(&self) -> Vec<(&Signature, bool)> {
        self.signatures
            .iter()
            .map(|s| (s, s.verifies(&self.digest)))
            .collect()
    }
}

/// Pack `component` with `manifest`: the component must load in the sandbox and export exactly
/// the interface version the manifest names. A manifest or signatures already in the component
/// are replaced (old signatures would not verify over the new digest). Returns the artifact's
/// bytes and what the sandbox read from the component.
pub fn pack(
    component: &[u8],
    manifest: &Manifest,
) -> Result<(Vec<u8>, ProgramInfo), ArtifactError> {
    manifest.check()?;
    let (mut bytes, info) = unpacked_and_loaded(component)?;
    if info.interface != manifest.interface {
        return Err(ArtifactError::InterfaceMismatch {
            manifest: manifest.interface.to_string(),
            component: info.interface.to_string(),
        });
    }
    append_custom(&mut bytes, MANIFEST_SECTION, &manifest.to_json());
    Ok((bytes, info))
}

/// [`pack`] with the manifest `manifest` makes for the interface the component exports (a
/// program packed by a tool that did not write its sources: `hymes learn`), loading it once.
pub fn pack_as_exported(
    component: &[u8],
    manifest: impl FnOnce(Version) -> Manifest,
) -> Result<(Vec<u8>, Manifest), ArtifactError> {
    let (mut bytes, info) = unpacked_and_loaded(component)?;
    let manifest = manifest(info.interface);
    manifest.check()?;
    append_custom(&mut bytes, MANIFEST_SECTION, &manifest.to_json());
    Ok((bytes, manifest))
}

/// `component` without a manifest or signatures, and what the sandbox read from it (it must
/// load).
fn unpacked_and_loaded(component: &[u8]) -> Result<(Vec<u8>, ProgramInfo), ArtifactError> {
    let layout = Layout::read(component)?;
    let cut: Vec<_> = [&layout.manifest, &layout.signatures]
        .into_iter()
        .flatten()
        .map(|(_, range)| range)
        .collect();
    let bytes = Layout::without(component, &cut);
    let info = Sandbox::new(Limits::default())?
        .load_through_user_cache(&bytes)?
        .info()
        .clone();
    Ok((bytes, info))
}

/// Add `key`'s signature over the artifact's digest (replacing an earlier one by the same key).
/// Only a packed artifact (one with a manifest) is signed.
pub fn sign(artifact: &[u8], key: &SecretKey) -> Result<Vec<u8>, ArtifactError> {
    let layout = Layout::read(artifact)?;
    let Some((manifest, _)) = &layout.manifest else {
        return Err(ArtifactError::NoManifest);
    };
    Manifest::from_json(manifest)?;
    let mut signatures = match &layout.signatures {
        Some((data, _)) => parse_list(data)?,
        None => Vec::new(),
    };
    let mut bytes = layout.unsigned(artifact);
    let signature = Signature::new(&Digest::of_bytes(&bytes), key);
    signatures.retain(|s| s.key_id != signature.key_id);
    signatures.push(signature);
    append_custom(&mut bytes, SIGNATURES_SECTION, &list_json(&signatures));
    Ok(bytes)
}
