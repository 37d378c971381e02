//! ed25519 keys and their files. Each file is one line of text, a type prefix and the 32 key
//! bytes in hex:
//!
//! ```text
//! <key-id>.key   hymes-ed25519-secret 9d61b19deffd5a60ba844af492ec2cc44449c5697b326919703bac031cae7f60
//! <key-id>.pub   hymes-ed25519-public d75a980182b10ab7d54bfed3c964073a0ee172f3daa62325af021a68f707511a
//! ```
//!
//! The key id is the first 16 hex digits of sha256(public key bytes). Secret key files are
//! created with mode 0600 and never overwritten.

use std::fmt;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use ed25519_dalek::{SigningKey, VerifyingKey};

use crate::KeyError;
use crate::digest::{Digest, from_hex, to_hex};

const SECRET_PREFIX: &str = "hymes-ed25519-secret";
const PUBLIC_PREFIX: &str = "hymes-ed25519-public";

/// A signing key.
#[derive(Clone)]
pub struct SecretKey(SigningKey);

/// A verifying key.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct PublicKey(pub(crate) VerifyingKey);

impl fmt::Debug for SecretKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "SecretKey({})", self.public().key_id())
    }
}

impl fmt::Debug for PublicKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "PublicKey({})", self.key_id())
    }
}

impl SecretKey {
    /// A fresh key from the operating system's entropy.
    pub fn generate() -> Result<SecretKey, KeyError> {
        let mut seed = [0u8; 32];
        getrandom::fill(&mut seed).map_err(|e| KeyError::Entropy {
            reason: e.to_string(),
        })?;
        Ok(SecretKey::from_seed(seed))
    }

    /// The key with this 32-byte seed (tests and reproducible fixtures).
    pub fn from_seed(seed: [u8; 32]) -> SecretKey {
        SecretKey(SigningKey::from_bytes(&seed))
    }

    /// Its public half.
    pub fn public(&self) -> PublicKey {
        PublicKey(self.0.verifying_key())
    }

    pub(crate) fn signing_key(&self) -> &SigningKey {
        &self.0
    }

    /// The file's line.
    pub fn to_line(&self) -> String {
        format!("{SECRET_PREFIX} {}\n", to_hex(&self.0.to_bytes()))
    }

    /// Parse a secret key file's text.
    pub fn parse(text: &str) -> Result<SecretKey, KeyError> {
        parse_line(text, SECRET_PREFIX, PUBLIC_PREFIX).map(SecretKey::from_seed)
    }

    /// Read a secret key file. On Unix the file must be private (no group or other
    /// permissions), as ssh asks of its keys: a key others can read signs for them too.
    pub fn read(path: &Path) -> Result<SecretKey, KeyError> {
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(path)
                .map_err(|source| KeyError::Io {
                    path: path.to_path_buf(),
                    source,
                })?
                .permissions()
                .mode()
                & 0o777;
            if mode & 0o077 != 0 {
                return Err(KeyError::Exposed {
                    path: path.to_path_buf(),
                    mode,
                });
            }
        }
        SecretKey::parse(&read_text(path)?).map_err(|e| in_file(e, path))
    }

    /// Write `<key-id>.key` and `<key-id>.pub` into `dir` (created if missing); their paths.
    pub fn write_pair(&self, dir: &Path) -> Result<(PathBuf, PathBuf), KeyError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| KeyError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let id = self.public().key_id();
        let secret = dir.join(format!("{id}.key"));
        let public = dir.join(format!("{id}.pub"));
        let mut options = std::fs::OpenOptions::new();
        options.write(true).create_new(true);
        #[cfg(unix)]
        std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
        options
            .open(&secret)
            .and_then(|mut f| f.write_all(self.to_line().as_bytes()))
            .map_err(io(&secret))?;
        std::fs::write(&public, self.public().to_line()).map_err(io(&public))?;
        Ok((secret, public))
    }
}

impl PublicKey {
    /// The first 16 hex digits of sha256 of the key bytes.
    pub fn key_id(&self) -> String {
        let digest = Digest::of_bytes(self.0.as_bytes());
        to_hex(&digest.0[..8])
    }

    /// The key bytes in hex.
    pub fn to_hex(&self) -> String {
        to_hex(self.0.as_bytes())
    }

    /// From 64 hex digits.
    pub fn from_hex(text: &str) -> Result<PublicKey, KeyError> {
        let bytes: [u8; 32] = from_hex(text)
            .and_then(|b| b.try_into().ok())
            .ok_or_else(|| KeyError::Text {
                reason: "a public key is 64 hex digits".into(),
            })?;
        PublicKey::from_bytes(&bytes)
    }

    fn from_bytes(bytes: &[u8; 32]) -> Result<PublicKey, KeyError> {
        VerifyingKey::from_bytes(bytes)
            .map(PublicKey)
            .map_err(|_| KeyError::Text {
                reason: "not a valid ed25519 public key".into(),
            })
    }

    /// The file's line.
    pub fn to_line(&self) -> String {
        format!("{PUBLIC_PREFIX} {}\n", self.to_hex())
    }

    /// Parse a public key file's text.
    pub fn parse(text: &str) -> Result<PublicKey, KeyError> {
        PublicKey::from_bytes(&parse_line(text, PUBLIC_PREFIX, SECRET_PREFIX)?)
    }

    /// Read a public key file.
    pub fn read(path: &Path) -> Result<PublicKey, KeyError> {
        PublicKey::parse(&read_text(path)?).map_err(|e| in_file(e, path))
    }
}

/// `<prefix> <64 hex>` on one line; `other` is the prefix of the other kind (a clearer error).
fn parse_line(text: &str, prefix: &str, other: &str) -> Result<[u8; 32], KeyError> {
    let line = text.trim();
    let reason = |reason: String| KeyError::Text { reason };
    if line.starts_with(other) {
        return Err(reason(format!(
            "a `{other}` key where a `{prefix}` key belongs"
        )));
    }
    let hex = line
        .strip_prefix(prefix)
        .and_then(|rest| rest.strip_prefix(' '))
        .ok_or_else(|| reason(format!("expected one line `{prefix} <64 hex digits>`")))?;
    from_hex(hex)
        .and_then(|b| b.try_into().ok())
        .ok_or_else(|| reason(format!("expected one line `{prefix} <64 hex digits>`")))
}

/// A key file is a line; anything big is not one.
fn read_text(path: &Path) -> Result<String, KeyError> {
    let bytes = std::fs::read(path).map_err(|source| KeyError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if bytes.len() > 4096 {
        return Err(KeyError::Format {
            path: path.to_path_buf(),
            reason: format!("{} bytes: too big for a key file", bytes.len()),
        });
    }
    String::from_utf8(bytes).map_err(|_| KeyError::Format {
        path: path.to_path_buf(),
        reason: "not text".into(),
    })
}

fn in_file(e: KeyError, path: &Path) -> KeyError {
    match e {
        KeyError::Text { reason } => KeyError::Format {
            path: path.to_path_buf(),
            reason,
        },
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_lines_round_trip_and_are_told_apart() {
        let key = SecretKey::from_seed([7; 32]);
        let public = key.public();
        assert_eq!(SecretKey::parse(&key.to_line()).unwrap().public(), public);
        assert_eq!(PublicKey::parse(&public.to_line()).unwrap(), public);
        assert_eq!(public.key_id().len(), 16);
        let e = PublicKey::parse(&key.to_line()).unwrap_err().to_string();
        assert!(e.contains("a `hymes-ed25519-secret` key where"), "{e}");
        assert!(SecretKey::parse("hymes-ed25519-secret 00").is_err());
        assert!(PublicKey::parse("").is_err());
    }

    #[cfg(unix)]
    #[test]
    fn the_secret_file_is_private_and_never_overwritten() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("hymes-keys-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let key = SecretKey::from_seed([9; 32]);
        let (secret, public) = key.write_pair(&dir).unwrap();
        let mode = std::fs::metadata(&secret).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600);
        assert_eq!(SecretKey::read(&secret).unwrap().public(), key.public());
        assert_eq!(PublicKey::read(&public).unwrap(), key.public());
        assert!(key.write_pair(&dir).is_err());

        // A copy others can read is refused, naming the fix.
        let exposed = dir.join("exposed.key");
        std::fs::write(&exposed, key.to_line()).unwrap();
        std::fs::set_permissions(&exposed, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = SecretKey::read(&exposed).unwrap_err();
        assert!(matches!(e, KeyError::Exposed { mode: 0o644, .. }), "{e:?}");
        assert!(e.to_string().contains("chmod 600"), "{e}");
        std::fs::set_permissions(&exposed, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(SecretKey::read(&exposed).unwrap().public(), key.public());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
