//! Signatures: ed25519 over the content digest, with a domain-separation prefix so that a
//! signature made for an artifact can never be replayed as a signature over anything else.
//!
//! ```text
//! signed message = "hymes-artifact-v1\0" ++ the 32 digest bytes
//! hymes:signatures = [{"key-id": "<16 hex>", "public-key": "<64 hex>", "signature": "<128 hex>"}, ...]
//! ```
//!
//! An entry carries its public key so `inspect` can say whether it verifies without a trust
//! directory; whether that key is *trusted* is the trust policy's question.

use ed25519_dalek::Signer as _;

use crate::digest::{from_hex, to_hex};
use crate::{ArtifactError, Digest, PublicKey, SecretKey};

/// Prefix of every signed message.
pub const SIGNING_DOMAIN: &[u8] = b"hymes-artifact-v1\0";
/// Most signatures one artifact may carry.
pub const MAX_SIGNATURES: usize = 64;

/// One entry of the `hymes:signatures` section.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct Signature {
    /// First 16 hex digits of sha256(public key).
    pub key_id: String,
    /// The signer's public key, 64 hex digits.
    pub public_key: String,
    /// The ed25519 signature, 128 hex digits.
    pub signature: String,
}

impl Signature {
    /// Sign `digest` with `key`.
    pub fn new(digest: &Digest, key: &SecretKey) -> Signature {
        let public = key.public();
        let signature = key.signing_key().sign(&message(digest));
        Signature {
            key_id: public.key_id(),
            public_key: public.to_hex(),
            signature: to_hex(&signature.to_bytes()),
        }
    }

    /// The entry's public key, when it is one and its key id matches it.
    pub fn public(&self) -> Option<PublicKey> {
        let key = PublicKey::from_hex(&self.public_key).ok()?;
        (key.key_id() == self.key_id).then_some(key)
    }

    /// Whether this entry is a valid signature over `digest` by its own public key.
    pub fn verifies(&self, digest: &Digest) -> bool {
        let Some(key) = self.public() else {
            return false;
        };
        let Some(bytes) = from_hex(&self.signature).and_then(|b| <[u8; 64]>::try_from(b).ok())
        else {
            return false;
        };
        let signature = ed25519_dalek::Signature::from_bytes(&bytes);
        key.0.verify_strict(&message(digest), &signature).is_ok()
    }
}

/// Parse the section's JSON.
pub(crate) fn parse_list(data: &[u8]) -> Result<Vec<Signature>, ArtifactError> {
    let list: Vec<Signature> =
        serde_json::from_slice(data).map_err(|e| ArtifactError::SignaturesNotJson {
            reason: e.to_string(),
        })?;
    if list.len() > MAX_SIGNATURES {
        return Err(ArtifactError::SignaturesNotJson {
            reason: format!("{} entries, more than {MAX_SIGNATURES}", list.len()),
        });
    }
    Ok(list)
}

/// The section's JSON.
pub(crate) fn list_json(list: &[Signature]) -> Vec<u8> {
    // A list of structs of strings always serialises.
    serde_json::to_vec(list).unwrap_or_default()
}

fn message(digest: &Digest) -> Vec<u8> {
    [SIGNING_DOMAIN, &digest.0].concat()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_signature_verifies_over_its_digest_only() {
        let key = SecretKey::from_seed([1; 32]);
        let digest = Digest::of_bytes(b"program");
        let sig = Signature::new(&digest, &key);
        assert!(sig.verifies(&digest));
        assert!(!sig.verifies(&Digest::of_bytes(b"programme")));

        let other = SecretKey::from_seed([2; 32]).public();
        let foreign = Signature {
            public_key: other.to_hex(),
            key_id: other.key_id(),
            ..sig.clone()
        };
        assert!(!foreign.verifies(&digest), "another key's name on it");
        let wrong_id = Signature {
            key_id: "0000000000000000".into(),
            ..sig.clone()
        };
        assert!(!wrong_id.verifies(&digest), "key id not of its key");
        let junk = Signature {
            signature: "zz".into(),
            ..sig
        };
        assert!(!junk.verifies(&digest));
    }

    #[test]
    fn the_list_round_trips_and_refuses_junk() {
        let sig = Signature::new(&Digest::of_bytes(b"x"), &SecretKey::from_seed([1; 32]));
        let list = vec![sig];
        assert_eq!(parse_list(&list_json(&list)).unwrap(), list);
        assert!(parse_list(b"{}").is_err());
        assert!(parse_list(b"[{\"key-id\": 1}]").is_err());
    }
}
