//! The artifact parser on arbitrary bytes: reading the sections, the trust check, signing.
//! Never a panic; a signed artifact reads back with the new signature verifying.
#![no_main]

use hymes_artifact::{Artifact, SecretKey, TrustPolicy, sign};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    let key = SecretKey::from_seed([7; 32]);
    let read = Artifact::read(bytes);
    let _ = TrustPolicy::new([key.public()]).check(bytes);
    if let Ok(artifact) = &read {
        let _ = artifact.checked_signatures();
    }
    if let Ok(signed) = sign(bytes, &key) {
        let artifact = Artifact::read(&signed).expect("a signed artifact reads back");
        let id = key.public().key_id();
        assert!(
            artifact
                .checked_signatures()
                .iter()
                .any(|(s, ok)| *ok && s.key_id == id),
            "the new signature verifies over the signed artifact's digest"
        );
    }
});
