//! Packing and signing the example program, then every way an artifact is refused: each with its
//! reason. Keys come from fixed seeds so that failures are reproducible.

#![allow(clippy::unwrap_used)]

use hymes_artifact::{
    Artifact, ArtifactError, Manifest, SecretKey, TrustError, TrustPolicy, pack, pack_as_exported,
    sign,
};
use hymes_runtime::{Limits, Sandbox, Version};
use hymes_tests::fixtures;

const MANIFEST: &str = include_str!("../m.example.toml");

fn key(seed: u8) -> SecretKey {
    SecretKey::from_seed([seed; 32])
}

fn packed() -> Vec<u8> {
    let manifest = Manifest::from_toml(MANIFEST).unwrap();
    pack(&fixtures().bytes("counting"), &manifest).unwrap().0
}

fn trusting(seed: u8) -> TrustPolicy {
    TrustPolicy::new([key(seed).public()])
}

fn refusal(policy: &TrustPolicy, bytes: &[u8]) -> TrustError {
    policy.check(bytes).unwrap_err()
}

/// A custom section by hand (for contents shorter than 128 bytes: one-byte LEB128 sizes).
fn custom(name: &str, data: &[u8]) -> Vec<u8> {
    let size = 1 + name.len() + data.len();
    assert!(size < 128);
    [
        &[0, size as u8, name.len() as u8][..],
        name.as_bytes(),
        data,
    ]
    .concat()
}

fn replace(bytes: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    assert_eq!(from.len(), to.len());
    let at = bytes.windows(from.len()).position(|w| w == from).unwrap();
    let mut out = bytes.to_vec();
    out[at..at + to.len()].copy_from_slice(to);
    out
}

#[test]
fn packed_and_signed_artifacts_still_load_and_keep_their_digest() {
    let sandbox = Sandbox::new(Limits::default()).unwrap();
    let packed = packed();
    let signed = sign(&packed, &key(1)).unwrap();
    sandbox.load(&packed).unwrap();
    sandbox.load(&signed).unwrap();
    let (a, b) = (
        Artifact::read(&packed).unwrap(),
        Artifact::read(&signed).unwrap(),
    );
    assert_eq!(a.digest, b.digest, "signatures are outside the digest");
    assert_eq!(b.manifest.unwrap().name, "press-n");
    assert_eq!(b.signatures.len(), 1);

    let verified = trusting(1).check(&signed).unwrap();
    assert_eq!(verified.digest, a.digest);
    assert_eq!(verified.signed_by, [key(1).public().key_id()]);

    let twice = sign(&sign(&signed, &key(2)).unwrap(), &key(1)).unwrap();
    assert_eq!(
        Artifact::read(&twice).unwrap().signatures.len(),
        2,
        "re-signing replaces"
    );
    trusting(2).check(&twice).unwrap();
}

#[test]
fn a_flipped_byte_in_the_code_is_tampering() {
    let signed = sign(&packed(), &key(1)).unwrap();
    let mut bad = signed.clone();
    // The middle of the file is inside the core module, which the top-level walk steps over.
    bad[signed.len() / 2] ^= 0x01;
    let e = refusal(&trusting(1), &bad);
    assert_eq!(e.kind(), "tampered", "{e}");
    assert!(
        e.to_string()
            .starts_with("tampered: none of the 1 signature(s) verifies"),
        "{e}"
    );
}

#[test]
fn a_flipped_byte_in_the_manifest_is_tampering() {
    let signed = sign(&packed(), &key(1)).unwrap();
    let bad = replace(&signed, b"\"press-n\"", b"\"press-m\"");
    assert_eq!(
        Artifact::read(&bad).unwrap().manifest.unwrap().name,
        "press-m"
    );
    assert_eq!(refusal(&trusting(1), &bad).kind(), "tampered");
}

#[test]
fn stripped_or_empty_signatures_are_unsigned() {
    let packed = packed();
    assert_eq!(refusal(&trusting(1), &packed), TrustError::Unsigned);
    let empty = [&packed[..], &custom("hymes:signatures", b"[]")].concat();
    assert_eq!(refusal(&trusting(1), &empty), TrustError::Unsigned);
    let e = refusal(&trusting(1), &packed).to_string();
    assert!(e.starts_with("unsigned:"), "{e}");
}

#[test]
fn a_foreign_signature_under_a_trusted_key_is_tampering() {
    let packed = packed();
    let mine = Artifact::read(&sign(&packed, &key(1)).unwrap())
        .unwrap()
        .signatures[0]
        .clone();
    let theirs = Artifact::read(&sign(&packed, &key(2)).unwrap())
        .unwrap()
        .signatures[0]
        .clone();
    let signed = sign(&packed, &key(1)).unwrap();
    let forged = replace(
        &signed,
        mine.signature.as_bytes(),
        theirs.signature.as_bytes(),
    );
    assert_eq!(refusal(&trusting(1), &forged).kind(), "tampered");
}

#[test]
fn a_valid_signature_by_an_untrusted_key_is_untrusted() {
    let signed = sign(&packed(), &key(2)).unwrap();
    let e = refusal(&trusting(1), &signed);
    assert_eq!(
        e,
        TrustError::Untrusted {
            key_ids: vec![key(2).public().key_id()]
        }
    );
    assert!(e.to_string().contains(&key(2).public().key_id()), "{e}");
}

#[test]
fn pack_refuses_a_manifest_with_another_interface_naming_both() {
    let text = MANIFEST.replace("interface = \"0.3.0\"", "interface = \"0.3.1\"");
    let manifest = Manifest::from_toml(&text).unwrap();
    let e = pack(&fixtures().bytes("counting"), &manifest).unwrap_err();
    assert_eq!(
        e,
        ArtifactError::InterfaceMismatch {
            manifest: "0.3.1".into(),
            component: "0.3.0".into()
        }
    );
    assert!(e.to_string().contains("hymes:program@0.3.1"), "{e}");
    assert!(e.to_string().contains("hymes:program@0.3.0"), "{e}");
}

#[test]
fn pack_as_exported_names_the_interface_the_component_exports() {
    let text = MANIFEST.replace("interface = \"0.3.0\"", "interface = \"0.1.0\"");
    let written = Manifest::from_toml(&text).unwrap();
    let mut asked = None;
    let (bytes, manifest) = pack_as_exported(&fixtures().bytes("counting"), |interface| {
        asked = Some(interface);
        Manifest {
            interface,
            ..written.clone()
        }
    })
    .unwrap();
    assert_eq!(asked, Some(Version::parse("0.3.0").unwrap()));
    assert_eq!(manifest.interface, Version::parse("0.3.0").unwrap());
    let artifact = Artifact::read(&bytes).unwrap();
    assert_eq!(artifact.manifest.as_ref(), Some(&manifest));
    assert_eq!(manifest.tasks, written.tasks);
    // What it makes is checked as pack checks a manifest.
    let e = pack_as_exported(&fixtures().bytes("counting"), |interface| Manifest {
        interface,
        name: " ".into(),
        ..written.clone()
    })
    .unwrap_err();
    assert!(e.to_string().contains("name"), "{e}");
}

#[test]
fn the_trust_path_applies_the_interface_rule_to_a_synthetic_host() {
    let signed = sign(&packed(), &key(1)).unwrap();
    let v = |major, minor| Version {
        major,
        minor,
        patch: 0,
    };
    // An older supported version runs on a host that also knows a newer one.
    trusting(1)
        .with_supported(&[v(0, 3), v(0, 4)])
        .check(&signed)
        .unwrap();
    let e = refusal(&trusting(1).with_supported(&[v(0, 1)]), &signed).to_string();
    assert!(
        e.contains("hymes:program@0.3.0, newer than this host's hymes:program@0.1.x"),
        "{e}"
    );
    let e = refusal(&trusting(1).with_supported(&[v(1, 0)]), &signed).to_string();
    assert!(e.contains("hymes:program@0.3.0, an unknown major"), "{e}");
    assert!(e.contains("hymes:program@1.0.x"), "{e}");
}

#[test]
fn garbage_truncated_and_malformed_artifacts_are_refused_with_their_reason() {
    let signed = sign(&packed(), &key(1)).unwrap();
    let policy = trusting(1);
    let cases: [(Vec<u8>, &str); 6] = [
        (b"garbage, not wasm".to_vec(), "not a WebAssembly file"),
        (Vec::new(), "not a WebAssembly file"),
        (signed[..signed.len() - 10].to_vec(), "truncated"),
        (signed[..signed.len() / 2].to_vec(), "truncated"),
        (b"\0asm\x01\0\0\0".to_vec(), "core WebAssembly module"),
        (
            [&signed[..], &custom("hymes:manifest", b"{}")].concat(),
            "duplicate `hymes:manifest` sections",
        ),
    ];
    for (bytes, expected) in cases {
        let e = refusal(&policy, &bytes);
        assert_eq!(e.kind(), "malformed", "{e}");
        assert!(e.to_string().contains(expected), "{expected}: {e}");
    }
    let junk = [
        &fixtures().bytes("counting")[..],
        &custom("hymes:manifest", b"{not json"),
    ]
    .concat();
    assert!(matches!(
        Artifact::read(&junk),
        Err(ArtifactError::ManifestNotJson { .. })
    ));
    assert!(matches!(
        sign(&junk, &key(1)),
        Err(ArtifactError::ManifestNotJson { .. })
    ));
    assert!(matches!(
        sign(&fixtures().bytes("counting"), &key(1)),
        Err(ArtifactError::NoManifest)
    ));
}

#[test]
fn no_single_flipped_byte_is_ever_admitted_and_none_panics() {
    let signed = sign(&packed(), &key(1)).unwrap();
    let policy = trusting(1);
    // The manifest and the signatures sit in the last few hundred bytes: every byte there, and
    // a spread of bytes through the code.
    let tail = signed.len().saturating_sub(1200);
    let positions = (0..tail).step_by(211).chain(tail..signed.len());
    let mut kinds = std::collections::BTreeSet::new();
    for at in positions {
        for mask in [0x01, 0x80] {
            let mut bad = signed.clone();
            bad[at] ^= mask;
            let e = policy
                .check(&bad)
                .expect_err(&format!("byte {at} ^ {mask:#x} admitted"));
            kinds.insert(e.kind());
            let _ = Artifact::read(&bad);
        }
    }
    for len in (0..signed.len())
        .step_by(997)
        .chain(signed.len() - 400..signed.len())
    {
        let e = policy.check(&signed[..len]).unwrap_err();
        kinds.insert(e.kind());
    }
    // All three ways of being refused show up in the sweep.
    for kind in ["malformed", "tampered", "unsigned"] {
        assert!(kinds.contains(kind), "{kinds:?}");
    }
}

/// A custom section of any size (LEB128 sizes).
fn custom_section(name: &str, data: &[u8]) -> Vec<u8> {
    let leb = |mut n: usize| {
        let mut out = Vec::new();
        loop {
            let byte = (n & 0x7f) as u8;
            n >>= 7;
            if n == 0 {
                out.push(byte);
                return out;
            }
            out.push(byte | 0x80);
        }
    };
    let body = [&leb(name.len())[..], name.as_bytes(), data].concat();
    [&[0u8][..], &leb(body.len()), &body].concat()
}

#[test]
fn a_signed_manifest_naming_another_version_than_the_component_exports_is_refused() {
    // `pack` refuses this pairing; an artifact put together by hand and signed must not pass
    // verification either. The component exports 0.1.0, the manifest says 0.3.0.
    let manifest = Manifest::from_toml(MANIFEST).unwrap();
    assert_eq!(manifest.interface.to_string(), "0.3.0");
    let mut bytes = fixtures().bytes("v0-1-0");
    bytes.extend(custom_section("hymes:manifest", &manifest.to_json()));
    let signed = sign(&bytes, &key(1)).unwrap();
    match refusal(&trusting(1), &signed) {
        TrustError::Malformed(ArtifactError::InterfaceMismatch {
            manifest,
            component,
        }) => assert_eq!((manifest.as_str(), component.as_str()), ("0.3.0", "0.1.0")),
        other => panic!("expected an interface mismatch, got {other:?}"),
    }
    // The packed example, whose manifest and exports agree, passes.
    trusting(1)
        .check(&sign(&packed(), &key(1)).unwrap())
        .unwrap();
}
