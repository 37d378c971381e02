//! Against a real registry: Debian's docker-registry (distribution 2.8), started on a loopback
//! port by `scripts/setup-registry` once per test process (and stopped when the process exits).
//! Skipped, saying exactly why, only when the registry cannot be installed on this machine.
//! The bad answers a registry can give (garbage, HTTP errors) come from a small fake server.

#![allow(clippy::unwrap_used)]

use std::io::{Read, Write};
use std::net::TcpListener;
use std::path::PathBuf;
use std::process::Command;
use std::sync::OnceLock;

use hymes_artifact::{Manifest, SecretKey, TrustError, TrustPolicy, pack, sign};
use hymes_registry::{
    Cache, Client, LAYER_MEDIA_TYPE, MANIFEST_MEDIA_TYPE, Options, Reference, RegistryError, pull,
};
use hymes_tests::{fixtures, workspace_root};

const MANIFEST: &str = include_str!("../../artifact/m.example.toml");

#[derive(Debug)]
struct Registry {
    address: String,
    storage: PathBuf,
}

/// The registry of this test process, or `None` (with the reason printed) when it cannot be
/// installed.
fn registry() -> Option<&'static Registry> {
    static STARTED: OnceLock<Option<Registry>> = OnceLock::new();
    STARTED
        .get_or_init(|| {
            let dir = std::env::temp_dir().join(format!("hymes-registry-{}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let out = Command::new(workspace_root().join("scripts/setup-registry"))
                .arg(&dir)
                .arg(std::process::id().to_string())
                .output()
                .unwrap();
            let stderr = String::from_utf8_lossy(&out.stderr);
            match out.status.code() {
                Some(0) => {}
                Some(3) => {
                    println!("registry tests skipped: {}", stderr.trim());
                    return None;
                }
                _ => panic!("scripts/setup-registry failed ({}): {stderr}", out.status),
            }
            let stdout = String::from_utf8_lossy(&out.stdout);
            let address = stdout.lines().last().unwrap().trim().to_string();
            Some(Registry {
                address,
                storage: dir.join("storage"),
            })
        })
        .as_ref()
}

fn key(seed: u8) -> SecretKey {
    SecretKey::from_seed([seed; 32])
}

/// The example program packed with `manifest` and signed by key `seed`.
fn artifact(manifest: &str, seed: u8) -> Vec<u8> {
    let manifest = Manifest::from_toml(manifest).unwrap();
    let packed = pack(&fixtures().bytes("counting"), &manifest).unwrap().0;
    sign(&packed, &key(seed)).unwrap()
}

fn manifest_with(version: &str, parent: Option<String>) -> String {
    let mut text = MANIFEST.replace("version = \"1.2.0\"", &format!("version = \"{version}\""));
    text = text
        .lines()
        .filter(|l| !l.starts_with("parent ="))
        .collect::<Vec<_>>()
        .join("\n");
    if let Some(parent) = parent {
        text = text.replacen(
            "interface =",
            &format!("parent = \"{parent}\"\ninterface ="),
            1,
        );
    }
    text
}

fn reference(registry: &Registry, path: &str) -> Reference {
    format!("oci://{}/{path}", registry.address)
        .parse()
        .unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hymes-oci-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn push_then_pull_by_tag_and_by_digest() {
    let Some(registry) = registry() else { return };
    let signed = artifact(&manifest_with("1.2.0", None), 1);
    let at = reference(registry, "lab-a/press-n");
    let client = Client::new(&at, &Options::default()).unwrap();
    let pushed = client.push(&at, &signed).unwrap();
    // No tag given: the manifest's version is the tag.
    assert_eq!(pushed.reference.tag.as_deref(), Some("1.2.0"));
    assert_eq!(
        pushed.artifact_digest,
        hymes_artifact::Digest::of_artifact(&signed).unwrap()
    );

    let by_tag = pull(&at.with_tag("1.2.0"), &Options::default(), None).unwrap();
    assert_eq!(by_tag.bytes, signed);
    assert_eq!(by_tag.manifest_digest, pushed.manifest_digest);
    assert_eq!(by_tag.reference.digest, Some(pushed.manifest_digest));
    let verified = TrustPolicy::new([key(1).public()])
        .check(&by_tag.bytes)
        .unwrap();
    assert_eq!(verified.digest, pushed.artifact_digest);

    // The wasm OCI layout, with the manifest as annotations.
    let m = &by_tag.manifest;
    assert_eq!(m.media_type.as_deref(), Some(MANIFEST_MEDIA_TYPE));
    assert_eq!(m.config.media_type, "application/vnd.wasm.config.v0+json");
    assert_eq!(m.layers[0].media_type, LAYER_MEDIA_TYPE);
    assert_eq!(m.annotations["org.opencontainers.image.title"], "press-n");
    assert_eq!(m.annotations["org.opencontainers.image.version"], "1.2.0");
    assert_eq!(m.annotations["dev.hymes.interface"], "hymes:program@0.3.0");

    // By digest, through a cache: the second pull asks no registry.
    let cache = Cache::new(scratch("cache"));
    let pinned = at.at_digest(pushed.manifest_digest);
    let first = pull(&pinned, &Options::default(), Some(&cache)).unwrap();
    assert!(!first.from_cache);
    assert_eq!(first.bytes, signed);
    let second = pull(&pinned, &Options::default(), Some(&cache)).unwrap();
    assert!(second.from_cache);
    assert_eq!(second.bytes, signed);

    // Pushing the same artifact again gives the same manifest digest (reproducible).
    assert_eq!(
        client.push(&at, &signed).unwrap().manifest_digest,
        pushed.manifest_digest
    );
}

#[test]
fn a_blob_tampered_with_in_the_registry_storage_is_refused() {
    let Some(registry) = registry() else { return };
    let signed = artifact(&manifest_with("2.0.0", None), 1);
    let at = reference(registry, "lab-a/tampered");
    let client = Client::new(&at, &Options::default()).unwrap();
    let pushed = client.push(&at, &signed).unwrap();
    let layer = hymes_registry::blob_digest(&signed);
    let hex = layer.trim_start_matches("sha256:");
    let data = registry
        .storage
        .join("docker/registry/v2/blobs/sha256")
        .join(&hex[..2])
        .join(hex)
        .join("data");
    let mut bytes = std::fs::read(&data).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0xff;
    std::fs::write(&data, &bytes).unwrap();
    let e = pull(&pushed.reference, &Options::default(), None).unwrap_err();
    assert!(matches!(e, RegistryError::DigestMismatch { .. }), "{e}");
    let text = e.to_string();
    assert!(
        text.contains("does not match its digest") && text.contains(hex),
        "{text}"
    );
}

#[test]
fn an_artifact_by_an_untrusted_signer_is_refused_after_the_pull() {
    let Some(registry) = registry() else { return };
    let signed = artifact(&manifest_with("3.0.0", None), 2);
    let at = reference(registry, "lab-c/press-n:3.0.0");
    Client::new(&at, &Options::default())
        .unwrap()
        .push(&at, &signed)
        .unwrap();
    let pulled = pull(&at, &Options::default(), None).unwrap();
    let e = TrustPolicy::new([key(1).public()])
        .check(&pulled.bytes)
        .unwrap_err();
    assert!(matches!(e, TrustError::Untrusted { .. }), "{e}");
}

#[test]
fn a_missing_tag_is_a_clear_error() {
    let Some(registry) = registry() else { return };
    let at = reference(registry, "lab-a/press-n:9.9.9");
    let e = pull(&at, &Options::default(), None).unwrap_err();
    assert!(matches!(e, RegistryError::NotFound { .. }), "{e}");
    assert_eq!(
        e.to_string(),
        format!("{at}: tag \"9.9.9\" not found in the registry")
    );
    let no_tag = reference(registry, "lab-a/press-n");
    let e = pull(&no_tag, &Options::default(), None).unwrap_err();
    assert!(e.to_string().contains("no tag or digest"), "{e}");
}

#[test]
fn a_layer_claiming_a_gigabyte_is_refused_by_size_before_download() {
    let Some(registry) = registry() else { return };
    let at = reference(registry, "lab-a/huge:1.0.0");
    let client = Client::new(&at, &Options::default()).unwrap();
    let config = br#"{"created":"1970-01-01T00:00:00Z","architecture":"wasm","os":"wasip2","layerDigests":[]}"#;
    let layer = b"\0asm small";
    client.upload(&at, config).unwrap();
    client.upload(&at, layer).unwrap();
    let manifest = serde_json::json!({
        "schemaVersion": 2,
        "mediaType": MANIFEST_MEDIA_TYPE,
        "config": {"mediaType": "application/vnd.wasm.config.v0+json",
                   "digest": hymes_registry::blob_digest(config), "size": config.len()},
        "layers": [{"mediaType": LAYER_MEDIA_TYPE, "digest": hymes_registry::blob_digest(layer),
                    "size": 1u64 << 30}],
    });
    client
        .put_manifest(&at, "1.0.0", &serde_json::to_vec(&manifest).unwrap())
        .unwrap();
    let e = pull(&at, &Options::default(), None).unwrap_err();
    assert!(
        matches!(
            e,
            RegistryError::TooLarge {
                size: 1073741824,
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("over the limit of 67108864 bytes; not fetched"),
        "{e}"
    );
}

#[test]
fn a_registry_that_is_down_is_a_clear_error() {
    // A port that was free a moment ago: nothing listens there.
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let at: Reference = format!("oci://127.0.0.1:{port}/lab-a/press-n:1.2.0")
        .parse()
        .unwrap();
    let e = pull(&at, &Options::default(), None).unwrap_err();
    assert!(matches!(e, RegistryError::Unreachable { .. }), "{e}");
    assert!(
        e.to_string()
            .starts_with(&format!("127.0.0.1:{port}: registry unreachable")),
        "{e}"
    );
}

/// A server answering every request with `answer`, for `count` requests.
fn fake(answer: &'static str, count: usize) -> String {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let address = listener.local_addr().unwrap().to_string();
    std::thread::spawn(move || {
        for stream in listener.incoming().take(count) {
            let mut stream = stream.unwrap();
            let mut buf = [0u8; 4096];
            let _ = stream.read(&mut buf);
            let _ = stream.write_all(answer.as_bytes());
        }
    });
    address
}

/// A server answering its requests with `answers` in turn, keeping each request's head.
fn recording(answers: Vec<String>) -> (String, std::sync::Arc<std::sync::Mutex<Vec<String>>>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let address = listener.local_addr().unwrap().to_string();
    let heads = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let seen = std::sync::Arc::clone(&heads);
    std::thread::spawn(move || {
        for (stream, answer) in listener.incoming().zip(answers) {
            let mut stream = stream.unwrap();
            let mut buf = [0u8; 8192];
            let n = stream.read(&mut buf).unwrap_or(0);
            seen.lock()
                .unwrap()
                .push(String::from_utf8_lossy(&buf[..n]).into_owned());
            let _ = stream.write_all(answer.as_bytes());
        }
    });
    (address, heads)
}

#[test]
fn credentials_never_go_over_plain_http_or_to_a_token_service_elsewhere() {
    let options = Options {
        credentials: Some(hymes_registry::Credentials::new("lab-a", "s3cret")),
        ..Options::default()
    };
    let sent_secret = |heads: &[String]| {
        heads
            .iter()
            .any(|h| h.to_ascii_lowercase().contains("authorization: basic"))
    };
    // A registry on plain HTTP that asks for Basic credentials: refused, nothing sent.
    let basic = "HTTP/1.1 401 Unauthorized\r\nWWW-Authenticate: Basic realm=\"r\"\r\nContent-Length: 0\r\nConnection: close\r\n\r\n".to_string();
    let (registry, heads) = recording(vec![basic.clone(), basic]);
    let at: Reference = format!("oci://{registry}/lab/p:1").parse().unwrap();
    let e = pull(&at, &options, None).unwrap_err();
    assert!(e.to_string().contains("sends them only over HTTPS"), "{e}");
    assert!(
        !sent_secret(&heads.lock().unwrap()),
        "{:?}",
        heads.lock().unwrap()
    );
    // A token service on another host (here another port): asked anonymously; the registry then
    // gets the token, and nothing else gets the secret.
    let (realm, realm_heads) = recording(vec![
        "HTTP/1.1 200 OK\r\nContent-Length: 15\r\nConnection: close\r\n\r\n{\"token\":\"t0k\"}"
            .to_string(),
    ]);
    let bearer = format!(
        "HTTP/1.1 401 Unauthorized\r\nWWW-Authenticate: Bearer realm=\"http://{realm}/token\",service=\"x\"\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
    );
    let missing =
        "HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\nConnection: close\r\n\r\n".to_string();
    let (registry, heads) = recording(vec![bearer, missing]);
    let at: Reference = format!("oci://{registry}/lab/p:1").parse().unwrap();
    let _ = pull(&at, &options, None);
    let realm_heads = realm_heads.lock().unwrap();
    assert_eq!(realm_heads.len(), 1, "the token was asked for");
    assert!(!sent_secret(&realm_heads), "{realm_heads:?}");
    let heads = heads.lock().unwrap();
    assert!(!sent_secret(&heads), "{heads:?}");
    assert!(
        heads
            .iter()
            .any(|h| h.to_ascii_lowercase().contains("authorization: bearer t0k")),
        "the registry's own token goes back to it: {heads:?}"
    );
}

#[test]
fn a_registry_answering_garbage_or_errors_is_a_clear_error() {
    let garbage = fake(
        "HTTP/1.1 200 OK\r\nContent-Length: 15\r\nConnection: close\r\n\r\n<html>hi</html>",
        1,
    );
    let at: Reference = format!("oci://{garbage}/lab/p:1").parse().unwrap();
    let e = pull(&at, &Options::default(), None).unwrap_err();
    assert!(matches!(e, RegistryError::Garbage { .. }), "{e}");
    assert!(
        e.to_string()
            .contains("tag \"1\": not a valid answer: manifest is not OCI JSON"),
        "{e}"
    );

    let failing = fake(
        "HTTP/1.1 500 Internal Server Error\r\nContent-Length: 9\r\nConnection: close\r\n\r\nboom\nmore",
        1,
    );
    let at: Reference = format!("oci://{failing}/lab/p:1").parse().unwrap();
    let e = pull(&at, &Options::default(), None).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!("{failing}: tag \"1\": HTTP 500: boom")
    );

    let denied = fake(
        "HTTP/1.1 401 Unauthorized\r\nWWW-Authenticate: Basic realm=\"r\"\r\nContent-Length: 0\r\nConnection: close\r\n\r\n",
        2,
    );
    let at: Reference = format!("oci://{denied}/lab/p:1").parse().unwrap();
    let options = Options {
        credentials: None,
        ..Options::default()
    };
    let e = pull(&at, &options, None).unwrap_err();
    assert!(matches!(e, RegistryError::Auth { status: 401, .. }), "{e}");

    let wrong_digest = "sha256:0000000000000000000000000000000000000000000000000000000000000000";
    let ok = fake(
        "HTTP/1.1 200 OK\r\nContent-Length: 2\r\nConnection: close\r\n\r\n{}",
        1,
    );
    let at: Reference = format!("oci://{ok}/lab/p@{wrong_digest}").parse().unwrap();
    let e = pull(&at, &Options::default(), None).unwrap_err();
    assert!(matches!(e, RegistryError::DigestMismatch { .. }), "{e}");
}

#[test]
fn lineage_walks_parent_digests_through_the_repository() {
    let Some(registry) = registry() else { return };
    let at = reference(registry, "lab-a/lineage");
    let client = Client::new(&at, &Options::default()).unwrap();
    let first = artifact(&manifest_with("1.0.0", None), 1);
    let first_digest = hymes_artifact::Digest::of_artifact(&first).unwrap();
    let second = artifact(&manifest_with("1.1.0", Some(first_digest.to_string())), 1);
    let second_digest = hymes_artifact::Digest::of_artifact(&second).unwrap();
    let third = artifact(&manifest_with("1.2.0", Some(second_digest.to_string())), 1);
    for bytes in [&first, &second, &third] {
        client.push(&at, bytes).unwrap();
    }
    let history =
        hymes_registry::lineage(&at.with_tag("1.2.0"), &Options::default(), None).unwrap();
    let versions: Vec<String> = history
        .generations
        .iter()
        .map(|g| g.artifact.manifest.as_ref().unwrap().version.to_string())
        .collect();
    assert_eq!(versions, ["1.2.0", "1.1.0", "1.0.0"]);
    assert_eq!(history.missing_parent, None);

    // A parent the repository does not hold is reported, not an error.
    let orphan = artifact(
        &manifest_with("5.0.0", Some("sha256:".to_string() + &"ab".repeat(32))),
        1,
    );
    client.push(&at, &orphan).unwrap();
    let history =
        hymes_registry::lineage(&at.with_tag("5.0.0"), &Options::default(), None).unwrap();
    assert_eq!(history.generations.len(), 1);
    assert!(history.missing_parent.is_some());
}
