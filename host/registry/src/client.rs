//! The few endpoints of the OCI distribution API that pushing and pulling one artifact needs,
//! over a blocking HTTP client:
//!
//! | step | request |
//! |---|---|
//! | resolve a tag or digest | `GET /v2/<repo>/manifests/<ref>` (the digest is sha256 of the body) |
//! | fetch the component | `GET /v2/<repo>/blobs/<digest>`, only after its descriptor's size passed the limit |
//! | upload a blob | `HEAD` it; if absent `POST /v2/<repo>/blobs/uploads/`, then `PUT <location>?digest=` |
//! | tag a manifest | `PUT /v2/<repo>/manifests/<tag>` |
//! | list tags (lineage) | `GET /v2/<repo>/tags/list` |
//!
//! A `401` with `WWW-Authenticate: Bearer realm=...` is answered the usual way (a token from the
//! realm, then the request once more); `Basic` with the credentials. Credentials go only over
//! HTTPS and only to the registry's own host and port: a realm elsewhere (or over plain HTTP) is
//! asked for an anonymous token, a registry over plain HTTP that wants them is an error, and a
//! token goes only to the registry's own origin (an upload `Location` elsewhere gets none).
//! Every body read is capped (manifests at [`MAX_MANIFEST_BYTES`], blobs at their descriptor's
//! size) and every blob is hashed against its digest before anything else sees it.

use std::sync::Mutex;
use std::time::Duration;

use hymes_artifact::{Artifact, Digest};
use ureq::http::{self, Response};

use crate::credentials::Credentials;
use crate::layout::{self, Descriptor, OciManifest};
use crate::{Reference, RegistryError};

/// The largest manifest or tag list read from a registry.
pub const MAX_MANIFEST_BYTES: u64 = 4 << 20;
/// The largest component fetched by default: the size every command loads a program file up to.
pub const MAX_ARTIFACT_BYTES: u64 = 64 << 20;

const ACCEPT: &str = "application/vnd.oci.image.manifest.v1+json, \
                      application/vnd.docker.distribution.manifest.v2+json";

/// How to talk to a registry.
#[derive(Debug, Clone)]
pub struct Options {
    /// Allow plain HTTP to a registry that is not on this machine.
    pub insecure: bool,
    /// Refuse a component layer larger than this, before fetching it.
    pub max_artifact_bytes: u64,
    /// Per request, end to end.
    pub timeout: Duration,
    /// Use these instead of looking in the environment and docker's config file.
    pub credentials: Option<Credentials>,
}

impl Default for Options {
    fn default() -> Options {
        Options {
            insecure: false,
            max_artifact_bytes: MAX_ARTIFACT_BYTES,
            timeout: Duration::from_secs(60),
            credentials: None,
        }
    }
}

/// A connection to one registry.
pub struct Client {
    agent: ureq::Agent,
    base: String,
    registry: String,
    credentials: Option<Credentials>,
    token: Mutex<Option<String>>,
    max_artifact_bytes: u64,
}

impl std::fmt::Debug for Client {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Client")
            .field("base", &self.base)
            .field("credentials", &self.credentials)
            .finish_non_exhaustive()
    }
}

/// What a push wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Pushed {
    /// The reference with its tag and the manifest digest.
    pub reference: Reference,
    /// The OCI manifest's digest (what `@sha256:` pins).
    pub manifest_digest: Digest,
    /// The artifact's content digest (what signatures cover).
    pub artifact_digest: Digest,
    /// Bytes of the component layer.
    pub size: u64,
}

/// A manifest fetched and checked against its digest.
#[derive(Debug, Clone)]
pub struct Resolved {
    pub digest: Digest,
    pub manifest: OciManifest,
    pub raw: Vec<u8>,
}

impl Client {
    /// A client for the registry of `reference`: HTTPS, or plain HTTP for a loopback registry (or
    /// any with `insecure`).
    pub fn new(reference: &Reference, options: &Options) -> Result<Client, RegistryError> {
        // ring as rustls' process-wide provider (ureq is built without one); a second install is a
        // no-op error. ring has no post-quantum key exchange (hence the deprecation); aws-lc-rs
        // has, at the price of a large C build; X25519 is what registries negotiate today.
        #[allow(deprecated)]
        let _ = rustls::crypto::ring::default_provider().install_default();
        let scheme = if reference.is_loopback() || options.insecure {
            "http"
        } else {
            "https"
        };
        let config = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(options.timeout))
            .max_redirects(5)
            .build();
        let credentials = match &options.credentials {
            Some(c) => Some(c.clone()),
            None => Credentials::for_registry(&reference.registry)?,
        };
        Ok(Client {
            agent: ureq::Agent::new_with_config(config),
            base: format!("{scheme}://{}", reference.registry),
            registry: reference.registry.clone(),
            credentials,
            token: Mutex::new(None),
            max_artifact_bytes: options.max_artifact_bytes,
        })
    }

    /// Fetch the manifest `reference` names (its digest if it has one, else its tag).
    pub fn resolve(&self, reference: &Reference) -> Result<Resolved, RegistryError> {
        let Some(at) = reference.manifest_ref() else {
            return Err(RegistryError::NoTagOrDigest {
                reference: reference.to_string(),
            });
        };
        let what = match &reference.digest {
            Some(d) => format!("manifest {d}"),
            None => format!("tag {at:?}"),
        };
        let url = format!("{}/v2/{}/manifests/{at}", self.base, reference.repository);
        let mut response = self.send("GET", &url, &what, Some(ACCEPT), None, None)?;
        let status = response.status().as_u16();
        if status == 404 {
            return Err(RegistryError::NotFound {
                reference: reference.to_string(),
                what,
            });
        }
        self.expect(&mut response, &[200], &what)?;
        if content_length(&response).is_some_and(|n| n > MAX_MANIFEST_BYTES) {
            return Err(RegistryError::TooLarge {
                reference: reference.to_string(),
                what,
                size: content_length(&response).unwrap_or_default(),
                limit: MAX_MANIFEST_BYTES,
            });
        }
        let raw = self.read(&mut response, MAX_MANIFEST_BYTES, reference, &what)?;
        let digest = Digest::of_bytes(&raw);
        if let Some(expected) = reference.digest
            && expected != digest
        {
            return Err(RegistryError::DigestMismatch {
                reference: reference.to_string(),
                what,
                expected: expected.to_string(),
                actual: digest.to_string(),
            });
        }
        let manifest = OciManifest::parse(&raw).map_err(|reason| self.garbage(&what, reason))?;
        Ok(Resolved {
            digest,
            manifest,
            raw,
        })
    }

    /// Fetch the component layer of a resolved manifest: its size is checked against the limit
    /// first, the read is capped at that size, and the bytes must hash to its digest.
    pub fn fetch_layer(
        &self,
        reference: &Reference,
        resolved: &Resolved,
    ) -> Result<Vec<u8>, RegistryError> {
        let layer =
            resolved
                .manifest
                .wasm_layer()
                .map_err(|reason| RegistryError::NotAnArtifact {
                    reference: reference.to_string(),
                    reason,
                })?;
        self.fetch_blob(reference, layer, self.max_artifact_bytes)
    }

    /// Fetch one blob by its descriptor, refusing it by size before any byte of it is fetched.
    pub fn fetch_blob(
        &self,
        reference: &Reference,
        descriptor: &Descriptor,
        limit: u64,
    ) -> Result<Vec<u8>, RegistryError> {
        let what = format!("blob {}", descriptor.digest);
        let expected: Digest =
            descriptor
                .digest
                .parse()
                .map_err(|reason| RegistryError::NotAnArtifact {
                    reference: reference.to_string(),
                    reason: format!("layer digest: {reason}"),
                })?;
        if descriptor.size > limit {
            return Err(RegistryError::TooLarge {
                reference: reference.to_string(),
                what: format!("layer {}", descriptor.digest),
                size: descriptor.size,
                limit,
            });
        }
        let url = format!("{}/v2/{}/blobs/{expected}", self.base, reference.repository);
        let mut response = self.send("GET", &url, &what, None, None, None)?;
        if response.status().as_u16() == 404 {
            return Err(RegistryError::NotFound {
                reference: reference.to_string(),
                what,
            });
        }
        self.expect(&mut response, &[200], &what)?;
        let bytes = self.read(&mut response, descriptor.size, reference, &what)?;
        let actual = Digest::of_bytes(&bytes);
        if actual != expected || bytes.len() as u64 != descriptor.size {
            return Err(RegistryError::DigestMismatch {
                reference: reference.to_string(),
                what,
                expected: format!("{expected} ({} bytes)", descriptor.size),
                actual: format!("{actual} ({} bytes)", bytes.len()),
            });
        }
        Ok(bytes)
    }

    /// Push a packed artifact: its config and component blobs, then the manifest under the
    /// reference's tag, or the artifact's version when it names none.
    pub fn push(&self, reference: &Reference, artifact: &[u8]) -> Result<Pushed, RegistryError> {
        let parts = Artifact::read(artifact)?;
        let manifest = parts
            .manifest
            .ok_or(hymes_artifact::ArtifactError::NoManifest)?;
        let tag = match &reference.tag {
            Some(tag) => tag.clone(),
            None => layout::version_tag(&manifest),
        };
        let (config, oci) = layout::build(artifact, &manifest, parts.digest);
        self.upload(reference, &config)?;
        self.upload(reference, artifact)?;
        let manifest_digest = self.put_manifest(reference, &tag, &oci)?;
        Ok(Pushed {
            reference: reference.with_tag(&tag).at_digest(manifest_digest),
            manifest_digest,
            artifact_digest: parts.digest,
            size: artifact.len() as u64,
        })
    }

    /// Put raw manifest bytes under a tag (for tools and tests that write their own).
    pub fn put_manifest(
        &self,
        reference: &Reference,
        tag: &str,
        manifest: &[u8],
    ) -> Result<Digest, RegistryError> {
        let what = format!("manifest for tag {tag:?}");
        let url = format!("{}/v2/{}/manifests/{tag}", self.base, reference.repository);
        let mut response = self.send(
            "PUT",
            &url,
            &what,
            None,
            Some(layout::MANIFEST_MEDIA_TYPE),
            Some(manifest.to_vec()),
        )?;
        self.expect(&mut response, &[200, 201], &what)?;
        Ok(Digest::of_bytes(manifest))
    }

    /// Upload a blob unless the repository has it already.
    pub fn upload(&self, reference: &Reference, blob: &[u8]) -> Result<(), RegistryError> {
        let digest = Digest::of_bytes(blob);
        let what = format!("blob {digest}");
        let repo = &reference.repository;
        let head = format!("{}/v2/{repo}/blobs/{digest}", self.base);
        let response = self.send("HEAD", &head, &what, None, None, None)?;
        if response.status().as_u16() == 200 {
            return Ok(());
        }
        let start = format!("{}/v2/{repo}/blobs/uploads/", self.base);
        let mut response = self.send("POST", &start, &what, None, None, Some(Vec::new()))?;
        self.expect(&mut response, &[202], &format!("upload of {what}"))?;
        let location = response
            .headers()
            .get("location")
            .and_then(|l| l.to_str().ok())
            .ok_or_else(|| self.garbage(&what, "upload answer without a Location".into()))?;
        let location = if location.starts_with("http://") || location.starts_with("https://") {
            location.to_string()
        } else {
            format!("{}{location}", self.base)
        };
        let join = if location.contains('?') { '&' } else { '?' };
        let url = format!("{location}{join}digest={}", encode(&digest.to_string()));
        let mut response = self.send(
            "PUT",
            &url,
            &what,
            None,
            Some("application/octet-stream"),
            Some(blob.to_vec()),
        )?;
        self.expect(&mut response, &[201, 204], &format!("upload of {what}"))
    }

    /// The repository's tags, sorted.
    pub fn tags(&self, reference: &Reference) -> Result<Vec<String>, RegistryError> {
        let what = "tag list".to_string();
        let url = format!("{}/v2/{}/tags/list", self.base, reference.repository);
        let mut response = self.send("GET", &url, &what, None, None, None)?;
        if response.status().as_u16() == 404 {
            return Err(RegistryError::NotFound {
                reference: reference.to_string(),
                what: "repository".into(),
            });
        }
        self.expect(&mut response, &[200], &what)?;
        let raw = self.read(&mut response, MAX_MANIFEST_BYTES, reference, &what)?;
        #[derive(serde::Deserialize)]
        struct Tags {
            tags: Option<Vec<String>>,
        }
        let tags: Tags = serde_json::from_slice(&raw)
            .map_err(|e| self.garbage(&what, format!("not a tag list: {e}")))?;
        let mut tags = tags.tags.unwrap_or_default();
        tags.sort();
        Ok(tags)
    }

    /// Whether `url` is on the registry's own origin (scheme, host and port of [`Client::base`]).
    fn own_origin(&self, url: &str) -> bool {
        url == self.base
            || url
                .strip_prefix(self.base.as_str())
                .is_some_and(|rest| rest.starts_with('/') || rest.starts_with('?'))
    }

    /// The credentials, where they may go to `url`: over HTTPS, to the registry's own host.
    fn credentials_for(&self, url: &str) -> Option<&Credentials> {
        self.credentials
            .as_ref()
            .filter(|_| url.starts_with("https://") && self.own_origin(url))
    }

    /// One request, answering an auth challenge once.
    fn send(
        &self,
        method: &str,
        url: &str,
        what: &str,
        accept: Option<&str>,
        content_type: Option<&str>,
        body: Option<Vec<u8>>,
    ) -> Result<Response<ureq::Body>, RegistryError> {
        let mut retried = false;
        loop {
            let auth = match self.token.lock().ok().and_then(|t| t.clone()) {
                Some(token) if self.own_origin(url) => Some(format!("Bearer {token}")),
                Some(_) => None,
                None if retried => self.credentials_for(url).map(Credentials::basic),
                None => None,
            };
            let mut builder = http::Request::builder().method(method).uri(url);
            if let Some(accept) = accept {
                builder = builder.header("Accept", accept);
            }
            if let Some(content_type) = content_type {
                builder = builder.header("Content-Type", content_type);
            }
            if let Some(auth) = auth {
                builder = builder.header("Authorization", auth);
            }
            let sent = match &body {
                Some(body) => builder.body(body.clone()).map(|r| self.agent.run(r)),
                None => builder.body(()).map(|r| self.agent.run(r)),
            };
            let response = sent
                .map_err(|e| self.garbage(what, format!("cannot build the request: {e}")))?
                .map_err(|e| RegistryError::Unreachable {
                    registry: self.registry.clone(),
                    reason: e.to_string(),
                })?;
            if response.status().as_u16() != 401 || retried {
                return Ok(response);
            }
            retried = true;
            let challenge = response
                .headers()
                .get("www-authenticate")
                .and_then(|c| c.to_str().ok())
                .unwrap_or_default()
                .to_string();
            if let Some(params) = challenge.strip_prefix("Bearer ") {
                let token = self.fetch_token(params, what)?;
                if let Ok(mut slot) = self.token.lock() {
                    *slot = Some(token);
                }
            } else if self.credentials.is_some() && self.credentials_for(url).is_none() {
                return Err(RegistryError::Auth {
                    registry: self.registry.clone(),
                    status: 401,
                    what: what.into(),
                    reason: format!(
                        "the registry wants credentials at {url}; hymes sends them only over \
                         HTTPS to the registry's own host"
                    ),
                });
            } else if self.credentials.is_none() {
                return Err(RegistryError::Auth {
                    registry: self.registry.clone(),
                    status: 401,
                    what: what.into(),
                    reason: "the registry wants credentials and none were found for it (docker \
                             login, a credential helper, or HYMES_REGISTRY_USERNAME and \
                             HYMES_REGISTRY_PASSWORD with HYMES_REGISTRY_HOST naming it)"
                        .into(),
                });
            }
        }
    }

    /// A bearer token from the challenge's realm.
    fn fetch_token(&self, params: &str, what: &str) -> Result<String, RegistryError> {
        let params = challenge_params(params);
        let get = |key: &str| {
            params
                .iter()
                .find(|(k, _)| k == key)
                .map(|(_, v)| v.as_str())
        };
        let Some(realm) = get("realm") else {
            return Err(self.garbage(what, "a Bearer challenge without a realm".into()));
        };
        let mut url = format!("{realm}?");
        for key in ["service", "scope"] {
            if let Some(value) = get(key) {
                url.push_str(&format!("{key}={}&", encode(value)));
            }
        }
        let mut builder = http::Request::builder()
            .method("GET")
            .uri(url.trim_end_matches(['?', '&']));
        // Basic credentials only to a realm on the registry's own host over HTTPS; anywhere
        // else the token is asked for anonymously.
        let url = url.trim_end_matches(['?', '&']).to_string();
        if let Some(creds) = self.credentials_for(&url) {
            builder = builder.header("Authorization", creds.basic());
        }
        let request = builder
            .body(())
            .map_err(|e| self.garbage(what, format!("bad token realm {realm:?}: {e}")))?;
        let mut response = self
            .agent
            .run(request)
            .map_err(|e| RegistryError::Unreachable {
                registry: self.registry.clone(),
                reason: format!("token service {realm}: {e}"),
            })?;
        let status = response.status().as_u16();
        if status != 200 {
            return Err(RegistryError::Auth {
                registry: self.registry.clone(),
                status,
                what: what.into(),
                reason: format!("the token service {realm} refused"),
            });
        }
        let raw = response
            .body_mut()
            .with_config()
            .limit(MAX_MANIFEST_BYTES)
            .read_to_vec()
            .map_err(|e| self.garbage(what, format!("token answer: {e}")))?;
        let value: serde_json::Value = serde_json::from_slice(&raw)
            .map_err(|e| self.garbage(what, format!("token answer is not JSON: {e}")))?;
        value
            .get("token")
            .or_else(|| value.get("access_token"))
            .and_then(|t| t.as_str())
            .map(str::to_string)
            .ok_or_else(|| self.garbage(what, "token answer without a token".into()))
    }

    /// An error unless the status is one of `ok`.
    fn expect(
        &self,
        response: &mut Response<ureq::Body>,
        ok: &[u16],
        what: &str,
    ) -> Result<(), RegistryError> {
        let status = response.status().as_u16();
        if ok.contains(&status) {
            return Ok(());
        }
        let body = response
            .body_mut()
            .with_config()
            .limit(4096)
            .read_to_vec()
            .map(|b| String::from_utf8_lossy(&b).into_owned())
            .unwrap_or_default();
        if status == 401 || status == 403 {
            return Err(RegistryError::Auth {
                registry: self.registry.clone(),
                status,
                what: what.into(),
                reason: first_line(&body),
            });
        }
        Err(RegistryError::Http {
            registry: self.registry.clone(),
            what: what.into(),
            status,
            body,
        })
    }

    /// The body, at most `limit` bytes.
    fn read(
        &self,
        response: &mut Response<ureq::Body>,
        limit: u64,
        reference: &Reference,
        what: &str,
    ) -> Result<Vec<u8>, RegistryError> {
        response
            .body_mut()
            .with_config()
            .limit(limit)
            .read_to_vec()
            .map_err(|e| match e {
                ureq::Error::BodyExceedsLimit(_) => RegistryError::TooLarge {
                    reference: reference.to_string(),
                    what: format!("{what} (the answer ran past it)"),
                    size: limit.saturating_add(1),
                    limit,
                },
                other => RegistryError::Unreachable {
                    registry: self.registry.clone(),
                    reason: format!("reading {what}: {other}"),
                },
            })
    }

    fn garbage(&self, what: &str, reason: String) -> RegistryError {
        RegistryError::Garbage {
            registry: self.registry.clone(),
            what: what.into(),
            reason,
        }
    }
}

fn content_length(response: &Response<ureq::Body>) -> Option<u64> {
    response
        .headers()
        .get("content-length")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse().ok())
}

fn first_line(body: &str) -> String {
    body.lines()
        .next()
        .unwrap_or("")
        .chars()
        .take(200)
        .collect()
}

/// `key="value",key=value` pairs of a `WWW-Authenticate` challenge.
fn challenge_params(text: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut rest = text.trim();
    while let Some((key, after)) = rest.split_once('=') {
        let key = key.trim().trim_start_matches(',').trim().to_string();
        let (value, next) = if let Some(quoted) = after.strip_prefix('"') {
            match quoted.split_once('"') {
                Some((value, next)) => (value.to_string(), next),
                None => (quoted.to_string(), ""),
            }
        } else {
            match after.split_once(',') {
                Some((value, next)) => (value.to_string(), next),
                None => (after.to_string(), ""),
            }
        };
        out.push((key, value));
        rest = next.trim_start_matches(',').trim();
    }
    out
}

/// Percent-encoding of everything but RFC 3986's unreserved characters.
fn encode(text: &str) -> String {
    text.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'.' | b'_' | b'~' => {
                (b as char).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_bearer_challenges_and_encodes_queries() {
        let params = challenge_params(
            r#"realm="https://auth.example/token",service="registry.example",scope="repository:lab/p:pull,push""#,
        );
        assert_eq!(
            params,
            [
                (
                    "realm".to_string(),
                    "https://auth.example/token".to_string()
                ),
                ("service".into(), "registry.example".into()),
                ("scope".into(), "repository:lab/p:pull,push".into()),
            ]
        );
        assert_eq!(encode("sha256:ab/c d"), "sha256%3Aab%2Fc%20d");
    }

    #[test]
    fn plain_http_only_for_loopback_registries_unless_insecure() {
        let client = |text: &str, insecure: bool| {
            let reference: Reference = text.parse().unwrap();
            let options = Options {
                insecure,
                credentials: Some(Credentials::new("u", "p")),
                ..Options::default()
            };
            Client::new(&reference, &options).unwrap().base
        };
        assert_eq!(
            client("oci://127.0.0.1:5000/p:1", false),
            "http://127.0.0.1:5000"
        );
        assert_eq!(
            client("oci://localhost:5000/p:1", false),
            "http://localhost:5000"
        );
        assert_eq!(client("oci://ghcr.io/lab/p:1", false), "https://ghcr.io");
        assert_eq!(
            client("oci://10.0.0.7:5000/p:1", false),
            "https://10.0.0.7:5000"
        );
        assert_eq!(
            client("oci://10.0.0.7:5000/p:1", true),
            "http://10.0.0.7:5000"
        );
        // Credentials over HTTPS to the registry's own host and port only.
        let with_creds = |text: &str, insecure: bool| {
            let reference: Reference = text.parse().unwrap();
            let options = Options {
                insecure,
                credentials: Some(Credentials::new("u", "p")),
                ..Options::default()
            };
            Client::new(&reference, &options).unwrap()
        };
        let ghcr = with_creds("oci://ghcr.io/lab/p:1", false);
        for (url, sent) in [
            ("https://ghcr.io/v2/lab/p/manifests/1", true),
            ("https://ghcr.io/token?service=ghcr.io", true),
            ("https://ghcr.io", true),
            ("https://auth.ghcr.io/token", false),
            ("https://ghcr.io.evil.example/token", false),
            ("https://ghcr.io:8443/token", false),
            ("https://ghcr.io@evil.example/token", false),
            ("http://ghcr.io/token", false),
        ] {
            assert_eq!(ghcr.credentials_for(url).is_some(), sent, "{url}");
        }
        assert!(!ghcr.own_origin("https://storage.example/upload?part=1"));
        let insecure = with_creds("oci://10.0.0.7:5000/p:1", true);
        assert!(
            insecure
                .credentials_for("http://10.0.0.7:5000/v2/")
                .is_none()
        );
        let local = with_creds("oci://127.0.0.1:5000/p:1", false);
        assert!(local.credentials_for("http://127.0.0.1:5000/v2/").is_none());
        // The secret never shows in what a client prints about itself.
        let reference: Reference = "oci://ghcr.io/lab/p:1".parse().unwrap();
        let options = Options {
            credentials: Some(Credentials::new("lab-a", "s3cret")),
            ..Options::default()
        };
        let shown = format!("{:?}", Client::new(&reference, &options).unwrap());
        assert!(
            shown.contains("lab-a") && !shown.contains("s3cret"),
            "{shown}"
        );
    }
}
