//! The manifest: what a program is, what it is for and where it came from. Written by hand (or by
//! the agent's tooling) as TOML, embedded in the artifact as JSON, both with kebab-case keys.
//! Unknown keys are refused so that a typo is not silently dropped.

use std::collections::BTreeMap;

use hymes_runtime::Version;

use crate::{ArtifactError, Digest};

/// Longest name, task id, editor or note we accept (bytes).
const MAX_TEXT: usize = 1024;
/// Largest embedded manifest (bytes of JSON).
pub const MAX_MANIFEST_BYTES: usize = 1 << 20;

/// A program's manifest.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct Manifest {
    /// Program name, e.g. `press-n`.
    pub name: String,
    /// The program's own semver version.
    pub version: semver::Version,
    /// The `hymes:program` interface version the component implements, `MAJOR.MINOR.PATCH`.
    #[serde(with = "interface_text")]
    pub interface: Version,
    /// Arena task ids or instruction families the program is for.
    #[serde(default)]
    pub tasks: Vec<String>,
    /// How it was built.
    #[serde(default)]
    pub build: BuildInfo,
    /// Digest of the program this one was edited from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parent: Option<Digest>,
    /// Edits that led here, oldest first.
    #[serde(default)]
    pub lineage: Vec<Edit>,
}

/// Build information; every field optional, free text.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct BuildInfo {
    /// Compiler and version, e.g. `rustc 1.95.0`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub toolchain: Option<String>,
    /// Where the source is, e.g. a repository and commit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// The command that built it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
}

/// One edit in a program's lineage.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct Edit {
    /// Who or what made the edit: `agent:<name>`, `human:<name>`.
    pub editor: String,
    /// The traces the edit was made from.
    #[serde(default)]
    pub traces: Vec<String>,
    /// Scores that motivated or resulted from the edit, by name (`tsr`, `csr`, ...).
    #[serde(default)]
    pub scores: BTreeMap<String, f64>,
    /// What changed, in a line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl Manifest {
    /// Parse and check a TOML manifest (`m.toml`).
    pub fn from_toml(text: &str) -> Result<Manifest, ArtifactError> {
        let manifest: Manifest =
            toml::from_str(text).map_err(|e| ArtifactError::ManifestNotToml {
                reason: e.message().to_string(),
            })?;
        manifest.check()?;
        Ok(manifest)
    }

    /// Parse and check the embedded JSON.
    pub fn from_json(bytes: &[u8]) -> Result<Manifest, ArtifactError> {
        if bytes.len() > MAX_MANIFEST_BYTES {
            return Err(ArtifactError::ManifestNotJson {
                reason: format!("{} bytes, more than {MAX_MANIFEST_BYTES}", bytes.len()),
            });
        }
        let manifest: Manifest =
            serde_json::from_slice(bytes).map_err(|e| ArtifactError::ManifestNotJson {
                reason: e.to_string(),
            })?;
        manifest.check()?;
        Ok(manifest)
    }

    /// The JSON embedded in the artifact: compact, fields in declaration order, maps sorted.
    pub fn to_json(&self) -> Vec<u8> {
        // A struct of strings, numbers, vectors and BTreeMaps with string keys always serialises.
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Refuse values that would mislead a reader or not round-trip.
    pub fn check(&self) -> Result<(), ArtifactError> {
        let invalid = |field, reason: String| Err(ArtifactError::InvalidManifest { field, reason });
        if self.name.trim().is_empty() {
            return invalid("name", "empty".into());
        }
        let texts = std::iter::once(("name", &self.name))
            .chain(self.tasks.iter().map(|t| ("tasks", t)))
            .chain(self.lineage.iter().map(|e| ("lineage.editor", &e.editor)))
            .chain(
                self.lineage
                    .iter()
                    .flat_map(|e| e.note.iter())
                    .map(|n| ("lineage.note", n)),
            )
            .chain(
                self.lineage
                    .iter()
                    .flat_map(|e| e.traces.iter())
                    .map(|t| ("lineage.traces", t)),
            );
        for (field, text) in texts {
            if text.len() > MAX_TEXT {
                return invalid(field, format!("{} bytes, more than {MAX_TEXT}", text.len()));
            }
            if text.chars().any(char::is_control) {
                return invalid(field, format!("{text:?} contains a control character"));
            }
        }
        for edit in &self.lineage {
            if let Some((name, value)) = edit.scores.iter().find(|(_, v)| !v.is_finite()) {
                return invalid("lineage.scores", format!("{name} = {value} is not finite"));
            }
        }
        Ok(())
    }
}

/// `interface = "0.1.0"` as text, parsed strictly by [`Version::parse`].
mod interface_text {
    use hymes_runtime::Version;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &Version, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(v)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Version, D::Error> {
        let text = String::deserialize(d)?;
        Version::parse(&text).ok_or_else(|| {
            serde::de::Error::custom(format!("interface {text:?} is not MAJOR.MINOR.PATCH"))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = include_str!("../m.example.toml");

    #[test]
    fn the_documented_example_parses_and_round_trips_through_json() {
        let m = Manifest::from_toml(EXAMPLE).unwrap();
        assert_eq!(m.name, "press-n");
        assert_eq!(m.interface.to_string(), "0.3.0");
        assert_eq!(m.lineage[0].scores["tsr"], 0.85);
        assert_eq!(Manifest::from_json(&m.to_json()).unwrap(), m);
    }

    #[test]
    fn bad_manifests_name_the_field() {
        let base = "name = \"p\"\nversion = \"1.0.0\"\ninterface = \"0.1.0\"\n";
        let bad = [
            (
                "name = \"p\"\nversion = \"1.0\"\ninterface = \"0.1.0\"\n",
                "version",
            ),
            (
                "name = \"p\"\nversion = \"1.0.0\"\ninterface = \"0.1\"\n",
                "interface",
            ),
            ("name = \"p\"\nversion = \"1.0.0\"\n", "interface"),
            (&format!("{base}colour = \"red\"\n"), "colour"),
            (&format!("{base}parent = \"md5:00\"\n"), "sha256"),
            (
                &format!("{base}[[lineage]]\neditor = \"a\"\nscores = {{ tsr = nan }}\n"),
                "not finite",
            ),
            (
                "name = \" \"\nversion = \"1.0.0\"\ninterface = \"0.1.0\"\n",
                "name",
            ),
            ("not toml at all = = =", "TOML"),
        ];
        for (text, expected) in bad {
            let e = Manifest::from_toml(text).unwrap_err().to_string();
            assert!(e.contains(expected), "{text:?}: {e}");
        }
        assert!(matches!(
            Manifest::from_json(b"{not json"),
            Err(ArtifactError::ManifestNotJson { .. })
        ));
    }
}
