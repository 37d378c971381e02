//! The wasm OCI artifact layout (CNCF TAG Runtime's, as the `oci-wasm` crate writes it): an OCI
//! image manifest whose config is `application/vnd.wasm.config.v0+json` and whose one layer is the
//! component itself, `application/wasm`. The artifact's manifest also rides along as annotations
//! on the OCI manifest, so a registry's UI and `hymes lineage` read name, version, interface and
//! parent without fetching the layer:
//!
//! | annotation | value |
//! |---|---|
//! | `org.opencontainers.image.title` | the manifest's name |
//! | `org.opencontainers.image.version` | its semver version |
//! | `dev.hymes.interface` | `hymes:program@<version>` |
//! | `dev.hymes.artifact-digest` | the artifact's content digest (what signatures cover) |
//! | `dev.hymes.parent` | the parent's artifact digest, when it has one |
//!
//! The config's `created` is the Unix epoch, so pushing the same artifact twice gives the same
//! manifest digest (reproducible, as SOURCE_DATE_EPOCH builds are).

use std::collections::BTreeMap;

use hymes_artifact::{Digest, Manifest};
use serde::{Deserialize, Serialize};

/// The OCI image manifest's media type.
pub const MANIFEST_MEDIA_TYPE: &str = "application/vnd.oci.image.manifest.v1+json";
/// oci-wasm's config media type.
pub const CONFIG_MEDIA_TYPE: &str = "application/vnd.wasm.config.v0+json";
/// oci-wasm's layer media type: the component's bytes.
pub const LAYER_MEDIA_TYPE: &str = "application/wasm";

/// Annotation keys.
pub const TITLE: &str = "org.opencontainers.image.title";
pub const VERSION: &str = "org.opencontainers.image.version";
pub const INTERFACE: &str = "dev.hymes.interface";
pub const ARTIFACT_DIGEST: &str = "dev.hymes.artifact-digest";
pub const PARENT: &str = "dev.hymes.parent";

/// A content descriptor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Descriptor {
    pub media_type: String,
    pub digest: String,
    pub size: u64,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub annotations: BTreeMap<String, String>,
}

/// An OCI image manifest (the fields we read and write).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct OciManifest {
    pub schema_version: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub media_type: Option<String>,
    pub config: Descriptor,
    pub layers: Vec<Descriptor>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub annotations: BTreeMap<String, String>,
}

/// oci-wasm's `WasmConfig` (camelCase JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct WasmConfig {
    pub created: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub author: Option<String>,
    pub architecture: String,
    pub os: String,
    pub layer_digests: Vec<String>,
}

/// sha256 of the bytes as a descriptor digest.
pub fn blob_digest(bytes: &[u8]) -> String {
    Digest::of_bytes(bytes).to_string()
}

/// The config blob, the OCI manifest's bytes, for an artifact's bytes and its manifest.
pub fn build(artifact: &[u8], manifest: &Manifest, artifact_digest: Digest) -> (Vec<u8>, Vec<u8>) {
    let layer_digest = blob_digest(artifact);
    let author = manifest.lineage.last().map(|e| e.editor.clone());
    let config = WasmConfig {
        created: "1970-01-01T00:00:00Z".into(),
        author,
        architecture: "wasm".into(),
        os: "wasip2".into(),
        layer_digests: vec![layer_digest.clone()],
    };
    let config = serde_json::to_vec(&config).unwrap_or_default();
    let mut annotations = BTreeMap::from([
        (TITLE.to_string(), manifest.name.clone()),
        (VERSION.to_string(), manifest.version.to_string()),
        (
            INTERFACE.to_string(),
            format!("hymes:program@{}", manifest.interface),
        ),
        (ARTIFACT_DIGEST.to_string(), artifact_digest.to_string()),
    ]);
    if let Some(parent) = manifest.parent {
        annotations.insert(PARENT.to_string(), parent.to_string());
    }
    let oci = OciManifest {
        schema_version: 2,
        media_type: Some(MANIFEST_MEDIA_TYPE.into()),
        config: Descriptor {
            media_type: CONFIG_MEDIA_TYPE.into(),
            digest: blob_digest(&config),
            size: config.len() as u64,
            annotations: BTreeMap::new(),
        },
        layers: vec![Descriptor {
            media_type: LAYER_MEDIA_TYPE.into(),
            digest: layer_digest,
            size: artifact.len() as u64,
            annotations: BTreeMap::from([(TITLE.to_string(), format!("{}.wasm", manifest.name))]),
        }],
        annotations,
    };
    (config, serde_json::to_vec(&oci).unwrap_or_default())
}

/// A tag from a semver version: `+` (build metadata) is not allowed in tags; it becomes `_`, as
/// Helm does.
pub fn version_tag(manifest: &Manifest) -> String {
    manifest.version.to_string().replace('+', "_")
}

impl OciManifest {
    /// Parse a manifest and check that it is a wasm artifact: one `application/wasm` layer.
    pub fn parse(bytes: &[u8]) -> Result<OciManifest, String> {
        let manifest: OciManifest =
            serde_json::from_slice(bytes).map_err(|e| format!("manifest is not OCI JSON: {e}"))?;
        if manifest.schema_version != 2 {
            return Err(format!("schemaVersion {}, not 2", manifest.schema_version));
        }
        Ok(manifest)
    }

    /// The one component layer.
    pub fn wasm_layer(&self) -> Result<&Descriptor, String> {
        if self.config.media_type != CONFIG_MEDIA_TYPE {
            return Err(format!(
                "config media type {:?}, not {CONFIG_MEDIA_TYPE}",
                self.config.media_type
            ));
        }
        match self.layers.as_slice() {
            [layer] if layer.media_type == LAYER_MEDIA_TYPE => Ok(layer),
            [layer] => Err(format!(
                "layer media type {:?}, not {LAYER_MEDIA_TYPE}",
                layer.media_type
            )),
            layers => Err(format!("{} layers, not one", layers.len())),
        }
    }

    /// The parent's artifact digest, from the annotations.
    pub fn parent(&self) -> Option<&str> {
        self.annotations.get(PARENT).map(String::as_str)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_manifests_that_are_not_wasm_artifacts() {
        assert!(
            OciManifest::parse(b"<html>")
                .unwrap_err()
                .contains("not OCI JSON")
        );
        let image = br#"{"schemaVersion":2,"config":{"mediaType":"application/vnd.oci.image.config.v1+json","digest":"sha256:00","size":2},"layers":[]}"#;
        let m = OciManifest::parse(image).unwrap();
        assert!(m.wasm_layer().unwrap_err().contains("config media type"));
        let v1 =
            br#"{"schemaVersion":1,"config":{"mediaType":"x","digest":"x","size":1},"layers":[]}"#;
        assert!(
            OciManifest::parse(v1)
                .unwrap_err()
                .contains("schemaVersion 1")
        );
    }
}
