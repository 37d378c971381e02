//! The top-level sections of a component, as byte ranges: where the manifest and the signatures
//! are, and what to cut out to compute the digest or to replace them.
//!
//! ```text
//! \0asm 0d 00 01 00 | section | section | ... | custom "hymes:manifest" | custom "hymes:signatures"
//!  magic  version     id (u8) size (LEB128 u32) contents
//! ```
//!
//! Only the top level is walked: a nested core module or component section is stepped over whole
//! (wasmparser 0.254 hands it over with its `unchecked_range`, which is checked against the file's
//! end here), so a custom section of the same name inside the code is never taken for ours.

use std::ops::Range;

use wasm_encoder::{ComponentSection, CustomSection};
use wasmparser::{Chunk, Encoding, Parser, Payload};

use crate::ArtifactError;

/// Name of the custom section holding the manifest (JSON).
pub const MANIFEST_SECTION: &str = "hymes:manifest";
/// Name of the custom section holding the signatures (JSON).
pub const SIGNATURES_SECTION: &str = "hymes:signatures";

/// Where our two sections are in a component.
#[derive(Debug, Default)]
pub(crate) struct Layout<'a> {
    /// The manifest section's data and the whole section's range.
    pub manifest: Option<(&'a [u8], Range<usize>)>,
    /// The signature section's data and the whole section's range.
    pub signatures: Option<(&'a [u8], Range<usize>)>,
    /// Every version of `hymes:program/program` the component exports at its top level (a
    /// sound program exports one).
    pub program_exports: Vec<&'a str>,
}

/// The export a program's interface version is read from.
const PROGRAM_EXPORT: &str = "hymes:program/program@";

impl<'a> Layout<'a> {
    /// Walk the top-level sections of `bytes`, which must be a whole component.
    pub fn read(bytes: &'a [u8]) -> Result<Layout<'a>, ArtifactError> {
        if !bytes.starts_with(b"\0asm") {
            return Err(ArtifactError::NotWasm);
        }
        let mut layout = Layout::default();
        let mut parser = Parser::new(0);
        let mut offset = 0usize;
        loop {
            let rest = bytes.get(offset..).unwrap_or_default();
            let (consumed, payload) = match parser.parse(rest, false) {
                Ok(Chunk::Parsed { consumed, payload }) => (consumed, payload),
                // With every byte given, "more data" at the very end means the file ends cleanly
                // between sections; anywhere else it ends inside one.
                Ok(Chunk::NeedMoreData(_)) if rest.is_empty() && offset >= 8 => break,
                Ok(Chunk::NeedMoreData(_)) => return Err(ArtifactError::Truncated { offset }),
                Err(e) => {
                    return Err(ArtifactError::Malformed {
                        offset: e.offset(),
                        reason: e.message().to_string(),
                    });
                }
            };
            let start = offset;
            offset += consumed;
            match payload {
                Payload::Version { encoding, .. } if encoding != Encoding::Component => {
                    return Err(ArtifactError::NotComponent);
                }
                Payload::ModuleSection {
                    unchecked_range, ..
                }
                | Payload::ComponentSection {
                    unchecked_range, ..
                } => {
                    if unchecked_range.end > bytes.len() {
                        return Err(ArtifactError::Truncated { offset: start });
                    }
                    offset = unchecked_range.end;
                }
                Payload::CustomSection(reader) => {
                    let slot = match reader.name() {
                        MANIFEST_SECTION => &mut layout.manifest,
                        SIGNATURES_SECTION => &mut layout.signatures,
                        _ => continue,
                    };
                    if slot.is_some() {
                        return Err(ArtifactError::DuplicateSection {
                            name: reader.name().to_string(),
                        });
                    }
                    *slot = Some((reader.data(), start..offset));
                }
                Payload::ComponentExportSection(reader) => {
                    for export in reader {
                        let export = export.map_err(|e| ArtifactError::Malformed {
                            offset: e.offset(),
                            reason: e.message().to_string(),
                        })?;
                        if let Some(version) = export.name.name.strip_prefix(PROGRAM_EXPORT) {
                            layout.program_exports.push(version);
                        }
                    }
                }
                Payload::End(_) => break,
                _ => {}
            }
        }
        Ok(layout)
    }

    /// The bytes with the given sections cut out.
    pub fn without(bytes: &[u8], cut: &[&Range<usize>]) -> Vec<u8> {
        let mut cut: Vec<&Range<usize>> = cut.to_vec();
        cut.sort_by_key(|r| r.start);
        let mut out = Vec::with_capacity(bytes.len());
        let mut at = 0;
        for range in cut {
            out.extend_from_slice(bytes.get(at..range.start).unwrap_or_default());
            at = range.end;
        }
        out.extend_from_slice(bytes.get(at..).unwrap_or_default());
        out
    }

    /// The bytes without the signature section: what the digest covers.
    pub fn unsigned(&self, bytes: &[u8]) -> Vec<u8> {
        match &self.signatures {
            Some((_, range)) => Layout::without(bytes, &[range]),
            None => bytes.to_vec(),
        }
    }
}

/// Append a custom section (wasm-encoder writes the id, the LEB128 size and the name).
pub(crate) fn append_custom(bytes: &mut Vec<u8>, name: &str, data: &[u8]) {
    CustomSection {
        name: name.into(),
        data: data.into(),
    }
    .append_to_component(bytes);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The smallest component: magic, version 0x0d, layer 1.
    const EMPTY: &[u8] = b"\0asm\x0d\x00\x01\x00";

    #[test]
    fn finds_appended_sections_and_cuts_them() {
        let mut bytes = EMPTY.to_vec();
        append_custom(&mut bytes, "other", b"x");
        append_custom(&mut bytes, MANIFEST_SECTION, b"{}");
        append_custom(&mut bytes, SIGNATURES_SECTION, b"[]");
        let layout = Layout::read(&bytes).unwrap();
        assert_eq!(layout.manifest.as_ref().unwrap().0, b"{}");
        assert_eq!(layout.signatures.as_ref().unwrap().0, b"[]");
        let unsigned = layout.unsigned(&bytes);
        let mut expected = EMPTY.to_vec();
        append_custom(&mut expected, "other", b"x");
        append_custom(&mut expected, MANIFEST_SECTION, b"{}");
        assert_eq!(unsigned, expected);
    }

    #[test]
    fn a_section_of_our_name_inside_a_nested_module_is_not_ours() {
        let mut module = b"\0asm\x01\x00\x00\x00".to_vec();
        append_custom(&mut module, MANIFEST_SECTION, b"{}");
        let mut bytes = EMPTY.to_vec();
        bytes.push(1); // a core module section
        bytes.push(u8::try_from(module.len()).unwrap());
        bytes.extend_from_slice(&module);
        let layout = Layout::read(&bytes).unwrap();
        assert!(layout.manifest.is_none());
        // The same module cut short is a truncated file, not a wild read.
        let cut = &bytes[..bytes.len() - 2];
        assert!(matches!(
            Layout::read(cut),
            Err(ArtifactError::Truncated { offset: 8 })
        ));
    }

    #[test]
    fn bad_inputs_are_typed() {
        assert!(matches!(Layout::read(b""), Err(ArtifactError::NotWasm)));
        assert!(matches!(
            Layout::read(b"hello world"),
            Err(ArtifactError::NotWasm)
        ));
        assert!(matches!(
            Layout::read(b"\0asm\x01\x00\x00\x00"),
            Err(ArtifactError::NotComponent)
        ));
        assert!(matches!(
            Layout::read(b"\0asm\x0d\x00"),
            Err(ArtifactError::Truncated { .. })
        ));
        let mut bytes = EMPTY.to_vec();
        append_custom(&mut bytes, MANIFEST_SECTION, b"{\"a\": 1}");
        let cut = &bytes[..bytes.len() - 3];
        assert!(matches!(
            Layout::read(cut),
            Err(ArtifactError::Truncated { .. })
        ));
        append_custom(&mut bytes, MANIFEST_SECTION, b"{}");
        assert!(matches!(
            Layout::read(&bytes),
            Err(ArtifactError::DuplicateSection { .. })
        ));
    }
}
