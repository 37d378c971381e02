//! The manifest parsers on arbitrary bytes: an artifact's embedded manifest (JSON), its input
//! manifest (TOML) and a policy folder's `manifest.toml`. Never a panic; a manifest that parses
//! and checks survives its own JSON round trip (what `pack` writes, `verify` reads).
#![no_main]

use std::path::Path;

use hymes_artifact::Manifest;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    let mut parsed = vec![Manifest::from_json(bytes)];
    if let Ok(text) = std::str::from_utf8(bytes) {
        parsed.push(Manifest::from_toml(text));
        let _ = hymes_policy::Manifest::parse(text, Path::new("manifest.toml"));
    }
    for manifest in parsed.into_iter().flatten() {
        if manifest.check().is_ok() {
            let back = Manifest::from_json(&manifest.to_json()).expect("its own JSON reads back");
            assert_eq!(back, manifest);
        }
    }
});
