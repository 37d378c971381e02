//! `oci://<registry>/<repository>[:<tag>][@sha256:<hex>]`: where an artifact lives in a registry.
//! The grammar is distribution's (docker/distribution `reference`): a registry host with an
//! optional port, a lower-case repository path, a tag of at most 128 word characters, dots and
//! dashes, and a sha256 digest. Neither a tag nor a digest means the tag is chosen later (`push`
//! tags with the artifact's version; a pull needs one or the other).

use std::fmt;
use std::str::FromStr;

use hymes_artifact::Digest;

use crate::ReferenceError;

/// The scheme every reference starts with.
pub const SCHEME: &str = "oci://";

/// A parsed `oci://` reference.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Reference {
    /// `host` or `host:port`.
    pub registry: String,
    /// `name` or `path/to/name`.
    pub repository: String,
    /// The tag, if one was given.
    pub tag: Option<String>,
    /// The manifest digest, if one was given (it wins over the tag).
    pub digest: Option<Digest>,
}

impl Reference {
    /// Whether `text` is meant as a registry reference (it starts with `oci://`).
    pub fn is_oci(text: &str) -> bool {
        text.starts_with(SCHEME)
    }

    /// The same repository, pinned to `digest`.
    pub fn at_digest(&self, digest: Digest) -> Reference {
        Reference {
            digest: Some(digest),
            ..self.clone()
        }
    }

    /// The same repository with `tag` (and no digest).
    pub fn with_tag(&self, tag: &str) -> Reference {
        Reference {
            tag: Some(tag.to_string()),
            digest: None,
            ..self.clone()
        }
    }

    /// What the manifest endpoint is asked for: the digest if any, else the tag.
    pub fn manifest_ref(&self) -> Option<String> {
        match (&self.digest, &self.tag) {
            (Some(d), _) => Some(d.to_string()),
            (None, Some(t)) => Some(t.clone()),
            (None, None) => None,
        }
    }

    /// The registry host without its port.
    pub fn host(&self) -> &str {
        match self.registry.rsplit_once(':') {
            Some((host, port)) if port.bytes().all(|b| b.is_ascii_digit()) => host,
            _ => &self.registry,
        }
    }

    /// Whether the registry is on this machine (plain HTTP is allowed there).
    pub fn is_loopback(&self) -> bool {
        let host = self.host();
        host == "localhost"
            || host == "[::1]"
            || host
                .parse::<std::net::Ipv4Addr>()
                .is_ok_and(|ip| ip.is_loopback())
    }
}

impl fmt::Display for Reference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{SCHEME}{}/{}", self.registry, self.repository)?;
        if let Some(tag) = &self.tag {
            write!(f, ":{tag}")?;
        }
        if let Some(digest) = &self.digest {
            write!(f, "@{digest}")?;
        }
        Ok(())
    }
}

impl FromStr for Reference {
    type Err = ReferenceError;

    fn from_str(text: &str) -> Result<Reference, ReferenceError> {
        let rest = match text.split_once("://") {
            Some(("oci", rest)) => rest,
            Some((scheme, _)) => {
                return Err(ReferenceError::Scheme {
                    text: text.to_string(),
                    scheme: scheme.to_string(),
                });
            }
            None => return Err(ReferenceError::NoScheme { text: text.into() }),
        };
        let bad = |reason: String| ReferenceError::Syntax {
            text: text.to_string(),
            reason,
        };
        let (rest, digest) = match rest.split_once('@') {
            Some((rest, digest)) => {
                let digest = digest
                    .parse::<Digest>()
                    .map_err(|reason| ReferenceError::Digest {
                        text: text.to_string(),
                        reason,
                    })?;
                (rest, Some(digest))
            }
            None => (rest, None),
        };
        let (registry, path) = rest
            .split_once('/')
            .ok_or_else(|| bad("no repository after the registry (oci://HOST/REPO:TAG)".into()))?;
        check_registry(registry).map_err(bad)?;
        // A `:` after the last `/` starts the tag (one before it is the registry's port).
        let (repository, tag) = match path.rsplit_once(':') {
            Some((repo, tag)) => (repo, Some(tag)),
            None => (path, None),
        };
        check_repository(repository).map_err(bad)?;
        if let Some(tag) = tag {
            check_tag(tag).map_err(bad)?;
        }
        Ok(Reference {
            registry: registry.to_string(),
            repository: repository.to_string(),
            tag: tag.map(str::to_string),
            digest,
        })
    }
}

fn check_registry(registry: &str) -> Result<(), String> {
    if registry.is_empty() {
        return Err("no registry host".into());
    }
    let (host, port) = match registry.rsplit_once(':') {
        Some((host, port)) if !host.ends_with(':') => (host, Some(port)),
        _ => (registry, None),
    };
    let host_ok = host == "[::1]"
        || (!host.is_empty()
            && host
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'.' || b == b'-')
            && !host.starts_with(['.', '-']));
    if !host_ok {
        return Err(format!(
            "registry host {host:?} is not a host name or IPv4 address"
        ));
    }
    if let Some(port) = port
        && !port.parse::<u16>().is_ok_and(|p| p != 0)
    {
        return Err(format!(
            "registry port {port:?} is not a port number (1-65535)"
        ));
    }
    Ok(())
}

/// distribution's path components: `[a-z0-9]+(?:(?:[._]|__|[-]*)[a-z0-9]+)*`, joined by `/`.
fn check_repository(repository: &str) -> Result<(), String> {
    if repository.is_empty() {
        return Err("empty repository name".into());
    }
    if repository.len() > 255 {
        return Err(format!(
            "repository name longer than 255 characters ({})",
            repository.len()
        ));
    }
    for component in repository.split('/') {
        let alnum = |b: u8| b.is_ascii_lowercase() || b.is_ascii_digit();
        let bytes = component.as_bytes();
        let ok = bytes.first().is_some_and(|&b| alnum(b))
            && bytes.last().is_some_and(|&b| alnum(b))
            && bytes
                .iter()
                .all(|&b| alnum(b) || matches!(b, b'.' | b'_' | b'-'))
            && !component.contains("..")
            && !component.contains("___")
            && !component.contains("._")
            && !component.contains("_.");
        if !ok {
            return Err(format!(
                "repository component {component:?}: lower-case letters and digits, separated by \
                 `.`, `_`, `__` or dashes"
            ));
        }
    }
    Ok(())
}

/// A tag: `[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}`.
pub(crate) fn check_tag(tag: &str) -> Result<(), String> {
    let word = |b: u8| b.is_ascii_alphanumeric() || b == b'_';
    let bytes = tag.as_bytes();
    let ok = !bytes.is_empty()
        && bytes.len() <= 128
        && word(bytes[0])
        && bytes.iter().all(|&b| word(b) || b == b'.' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(format!(
            "tag {tag:?}: 1-128 letters, digits, `_`, `.` or `-`, not starting with `.` or `-`"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Reference, ReferenceError> {
        text.parse()
    }

    #[test]
    fn parses_registry_port_repository_tag_and_digest() {
        let hex = "ab".repeat(32);
        let r = parse(&format!(
            "oci://127.0.0.1:5000/labs/a/counting:1.2.0@sha256:{hex}"
        ))
        .unwrap();
        assert_eq!(r.registry, "127.0.0.1:5000");
        assert_eq!(r.host(), "127.0.0.1");
        assert_eq!(r.repository, "labs/a/counting");
        assert_eq!(r.tag.as_deref(), Some("1.2.0"));
        assert_eq!(r.digest.unwrap().to_string(), format!("sha256:{hex}"));
        assert!(r.is_loopback());
        assert_eq!(
            r.to_string(),
            format!("oci://127.0.0.1:5000/labs/a/counting:1.2.0@sha256:{hex}")
        );
        let bare = parse("oci://ghcr.io/lab/prog").unwrap();
        assert_eq!((bare.tag, bare.digest), (None, None));
        assert!(!parse("oci://ghcr.io/lab/prog:v1").unwrap().is_loopback());
        assert!(parse("oci://localhost:5000/p:v1").unwrap().is_loopback());
    }

    #[test]
    fn refuses_each_bad_reference_with_what_is_wrong() {
        let cases = [
            ("ghcr.io/lab/prog:v1", "no scheme"),
            ("https://ghcr.io/lab/prog:v1", "unknown scheme `https`"),
            ("oci://ghcr.io", "no repository"),
            ("oci:///prog:v1", "no registry host"),
            ("oci://gh cr.io/prog:v1", "not a host name"),
            ("oci://host:99999/prog:v1", "not a port number"),
            ("oci://host/Prog:v1", "repository component \"Prog\""),
            ("oci://host/a//b:v1", "repository component \"\""),
            ("oci://host/prog:", "tag \"\""),
            ("oci://host/prog:-v1", "tag \"-v1\""),
            ("oci://host/prog@sha256:12", "not 64 hex digits"),
            ("oci://host/prog@md5:12", "does not start with `sha256:`"),
        ];
        for (text, expected) in cases {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.contains(expected), "{text}: {e}");
            assert!(
                e.contains(text),
                "{text}: the error names the reference: {e}"
            );
        }
    }
}
