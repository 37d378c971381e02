//! Credentials for a registry, per registry host, found the way docker and its tools find them:
//!
//! 1. `HYMES_REGISTRY_USERNAME` and `HYMES_REGISTRY_PASSWORD`, for the registry
//!    `HYMES_REGISTRY_HOST` names (`host` or `host:port`) and no other; set without it they are
//!    refused (a secret for every registry is a secret for whichever one a reference names);
//! 2. a file in docker's `config.json` form: `$HYMES_REGISTRY_AUTH_FILE`, else
//!    `$DOCKER_CONFIG/config.json`, else `~/.docker/config.json`. In it, for the registry's
//!    host: its `credHelpers` entry (the helper `docker-credential-<name> get` is run with the
//!    host on its standard input, as docker runs it), else its `auths` entry (`auth` is base64 of
//!    `user:password`, as `docker login` writes it), else the `credsStore` helper.
//!
//! An entry is for exactly one host and port. No credentials means anonymous access. The client
//! sends them only over HTTPS, and only to the registry's own host ([`crate::Client`]). The secret
//! is never printed: `Debug` shows the user only.

use std::path::{Path, PathBuf};

use base64::Engine as _;

use crate::RegistryError;

/// A user and password (or token) for basic auth and token requests.
#[derive(Clone, PartialEq, Eq)]
pub struct Credentials {
    pub username: String,
    password: String,
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Credentials")
            .field("username", &self.username)
            .field("password", &"<redacted>")
            .finish()
    }
}

impl Credentials {
    pub fn new(username: impl Into<String>, password: impl Into<String>) -> Credentials {
        Credentials {
            username: username.into(),
            password: password.into(),
        }
    }

    /// The `Authorization: Basic` header value.
    pub(crate) fn basic(&self) -> String {
        let raw = format!("{}:{}", self.username, self.password);
        format!(
            "Basic {}",
            base64::engine::general_purpose::STANDARD.encode(raw)
        )
    }

    /// Credentials for `registry` (`host` or `host:port`) from the environment, then the auth
    /// file (see the module docs).
    pub fn for_registry(registry: &str) -> Result<Option<Credentials>, RegistryError> {
        Credentials::for_registry_in(registry, &|name| std::env::var(name).ok())
    }

    /// [`Credentials::for_registry`] with the environment `env` (tests).
    fn for_registry_in(
        registry: &str,
        env: &dyn Fn(&str) -> Option<String>,
    ) -> Result<Option<Credentials>, RegistryError> {
        let var = |name: &str| env(name).filter(|v| !v.is_empty());
        match (var(USERNAME_VAR), var(PASSWORD_VAR), var(HOST_VAR)) {
            (Some(user), Some(password), Some(host)) => {
                if same_host(&host, registry) {
                    return Ok(Some(Credentials::new(user, password)));
                }
            }
            (None, None, _) => {}
            _ => {
                return Err(RegistryError::Credentials {
                    reason: format!(
                        "{USERNAME_VAR} and {PASSWORD_VAR} are sent to the one registry {HOST_VAR} \
                         names: set all three, or none"
                    ),
                });
            }
        }
        match auth_file(&var) {
            Some(path) if path.exists() => from_docker_config(&path, registry),
            _ => Ok(None),
        }
    }
}

/// The user of the credentials `HYMES_REGISTRY_HOST` names.
pub const USERNAME_VAR: &str = "HYMES_REGISTRY_USERNAME";
pub const PASSWORD_VAR: &str = "HYMES_REGISTRY_PASSWORD";
/// The one registry (`host` or `host:port`) the variables' credentials are for.
pub const HOST_VAR: &str = "HYMES_REGISTRY_HOST";
/// A file in docker's `config.json` form, read instead of docker's own.
pub const AUTH_FILE_VAR: &str = "HYMES_REGISTRY_AUTH_FILE";

/// How long a credential helper may take, and how much it may print.
const HELPER_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);
const HELPER_MAX_BYTES: usize = 64 << 10;

/// Whether `entry` (an `auths` key or `HYMES_REGISTRY_HOST`: a host, `host:port`, or a URL) is
/// the registry `registry`: the same host and port, case aside.
fn same_host(entry: &str, registry: &str) -> bool {
    let entry = entry
        .trim()
        .trim_start_matches("https://")
        .trim_start_matches("http://");
    let host = entry.split('/').next().unwrap_or("");
    host.eq_ignore_ascii_case(registry)
}

fn auth_file(var: &dyn Fn(&str) -> Option<String>) -> Option<PathBuf> {
    if let Some(file) = var(AUTH_FILE_VAR) {
        return Some(PathBuf::from(file));
    }
    if let Some(dir) = var("DOCKER_CONFIG") {
        return Some(PathBuf::from(dir).join("config.json"));
    }
    var("HOME").map(|home| PathBuf::from(home).join(".docker/config.json"))
}

/// The credentials for `registry` in the docker config file at `path`: its credential helper,
/// else its `auths` entry, else the `credsStore` helper.
pub fn from_docker_config(
    path: &Path,
    registry: &str,
) -> Result<Option<Credentials>, RegistryError> {
    from_docker_config_with(
        path,
        registry,
        &|name| format!("docker-credential-{name}").into(),
        HELPER_TIMEOUT,
    )
}

/// [`from_docker_config`] with `helper` naming the program of a helper (tests).
fn from_docker_config_with(
    path: &Path,
    registry: &str,
    helper: &dyn Fn(&str) -> PathBuf,
    timeout: std::time::Duration,
) -> Result<Option<Credentials>, RegistryError> {
    let bad = |reason: String| RegistryError::Credentials {
        reason: format!("{}: {reason}", path.display()),
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let config: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
    let helper_named = |key: &str| -> Result<Option<String>, RegistryError> {
        match config.get(key) {
            None => Ok(None),
            Some(serde_json::Value::String(name)) => Ok(Some(name.clone())),
            Some(_) => Err(bad(format!("`{key}` is not a helper's name"))),
        }
    };
    if let Some(helpers) = config.get("credHelpers").and_then(|h| h.as_object())
        && let Some((_, name)) = helpers.iter().find(|(key, _)| same_host(key, registry))
    {
        let name = name
            .as_str()
            .ok_or_else(|| bad(format!("credHelpers.{registry} is not a helper's name")))?;
        return run_helper(name, registry, helper, timeout).map_err(bad);
    }
    let entry = config
        .get("auths")
        .and_then(|a| a.as_object())
        .and_then(|auths| auths.iter().find(|(key, _)| same_host(key, registry)));
    let Some((_, entry)) = entry else {
        return match helper_named("credsStore")? {
            Some(name) if !name.is_empty() => {
                run_helper(&name, registry, helper, timeout).map_err(bad)
            }
            _ => Ok(None),
        };
    };
    if let Some(auth) = entry.get("auth").and_then(|a| a.as_str()) {
        let decoded = base64::engine::general_purpose::STANDARD
            .decode(auth.trim())
            .map_err(|_| bad(format!("auths.{registry}.auth is not base64")))?;
        let decoded = String::from_utf8(decoded)
            .map_err(|_| bad(format!("auths.{registry}.auth is not UTF-8")))?;
        let (user, password) = decoded.split_once(':').ok_or_else(|| {
            bad(format!(
                "auths.{registry}.auth is not base64 of user:password"
            ))
        })?;
        return Ok(Some(Credentials::new(user, password)));
    }
    match (
        entry.get("username").and_then(|u| u.as_str()),
        entry.get("password").and_then(|p| p.as_str()),
    ) {
        (Some(user), Some(password)) => Ok(Some(Credentials::new(user, password))),
        _ => Ok(None),
    }
}

/// `docker-credential-<name> get` with `registry` on its standard input (docker's credential
/// helper protocol): its `Username` and `Secret`, or None when it has none for the host.
fn run_helper(
    name: &str,
    registry: &str,
    helper: &dyn Fn(&str) -> PathBuf,
    timeout: std::time::Duration,
) -> Result<Option<Credentials>, String> {
    use std::io::{Read, Write};
    use std::process::{Command, Stdio};
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
    {
        return Err(format!("{name:?} is not a credential helper's name"));
    }
    let program = helper(name);
    let what = format!("the credential helper {}", program.display());
    let mut child = Command::new(&program)
        .arg("get")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot run {what}: {e}"))?;
    if let Some(mut stdin) = child.stdin.take() {
        let _ = stdin.write_all(registry.as_bytes());
    }
    // Read what it prints on threads of their own (bounded), so a helper that never ends or
    // prints without end is stopped at the timeout.
    let read = |pipe: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut out = Vec::new();
            if let Some(p) = pipe {
                let _ = p.take(HELPER_MAX_BYTES as u64 + 1).read_to_end(&mut out);
            }
            out
        })
    };
    let stdout = read(
        child
            .stdout
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let stderr = read(
        child
            .stderr
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let started = std::time::Instant::now();
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status,
            Ok(None) if started.elapsed() < timeout => {
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            Ok(None) => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(format!(
                    "{what} did not answer within {:.1} s",
                    timeout.as_secs_f64()
                ));
            }
            Err(e) => return Err(format!("{what}: {e}")),
        }
    };
    let out = stdout.join().unwrap_or_default();
    let err = stderr.join().unwrap_or_default();
    // What a helper says goes to a terminal: its first line, without control characters.
    let text = |b: &[u8]| crate::error::first_line(&String::from_utf8_lossy(b));
    if !status.success() {
        // docker's helpers say this when they hold nothing for the host.
        if String::from_utf8_lossy(&out).contains("credentials not found")
            || String::from_utf8_lossy(&err).contains("credentials not found")
        {
            return Ok(None);
        }
        return Err(format!("{what} failed ({status}): {}", text(&err)));
    }
    if out.len() > HELPER_MAX_BYTES {
        return Err(format!("{what} printed more than {HELPER_MAX_BYTES} bytes"));
    }
    let answer: serde_json::Value =
        serde_json::from_slice(&out).map_err(|e| format!("{what} did not print JSON: {e}"))?;
    match (
        answer.get("Username").and_then(|u| u.as_str()),
        answer.get("Secret").and_then(|s| s.as_str()),
    ) {
        (Some(user), Some(secret)) if !secret.is_empty() => {
            Ok(Some(Credentials::new(user, secret)))
        }
        _ => Err(format!("{what} printed no Username and Secret")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_docker_auths_and_never_shows_the_password() {
        let dir = std::env::temp_dir().join(format!("hymes-creds-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("config.json");
        // base64("lab-a:s3cret")
        std::fs::write(
            &path,
            r#"{"auths":{"https://ghcr.io":{"auth":"bGFiLWE6czNjcmV0"},"other.io":{"auth":"!!"}}}"#,
        )
        .unwrap();
        let creds = from_docker_config(&path, "ghcr.io").unwrap().unwrap();
        assert_eq!(creds, Credentials::new("lab-a", "s3cret"));
        assert!(!format!("{creds:?}").contains("s3cret"));
        assert_eq!(from_docker_config(&path, "quay.io").unwrap(), None);
        let e = from_docker_config(&path, "other.io")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not base64"), "{e}");
        std::fs::write(&path, "{").unwrap();
        let e = from_docker_config(&path, "ghcr.io")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not JSON"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_entry_is_for_its_own_host_and_port_only() {
        assert!(same_host("https://ghcr.io", "ghcr.io"));
        assert!(same_host("GHCR.io/v2/", "ghcr.io"));
        assert!(!same_host("ghcr.io", "ghcr.io.evil.example"));
        assert!(!same_host("ghcr.io.evil.example", "ghcr.io"));
        assert!(!same_host("127.0.0.1:5000", "127.0.0.1:5001"));
        assert!(!same_host("127.0.0.1", "127.0.0.1:5000"));
    }

    #[test]
    fn the_variables_are_for_the_registry_they_name_and_no_other() {
        let env = |host: Option<&'static str>| {
            move |name: &str| match name {
                USERNAME_VAR => Some("lab-a".to_string()),
                PASSWORD_VAR => Some("s3cret".to_string()),
                HOST_VAR => host.map(str::to_string),
                // No auth file anywhere.
                "HOME" | "DOCKER_CONFIG" => Some("/nonexistent-hymes-test".to_string()),
                _ => None,
            }
        };
        let for_ghcr = env(Some("ghcr.io"));
        assert_eq!(
            Credentials::for_registry_in("ghcr.io", &for_ghcr).unwrap(),
            Some(Credentials::new("lab-a", "s3cret"))
        );
        assert_eq!(
            Credentials::for_registry_in("evil.example", &for_ghcr).unwrap(),
            None,
            "another registry gets nothing"
        );
        let e = Credentials::for_registry_in("ghcr.io", &env(None)).unwrap_err();
        assert!(e.to_string().contains("HYMES_REGISTRY_HOST"), "{e}");
    }

    #[cfg(unix)]
    #[test]
    fn credential_helpers_answer_for_their_host() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("hymes-helpers-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let script = |name: &str, body: &str| {
            let path = dir.join(format!("docker-credential-{name}"));
            std::fs::write(&path, format!("#!/bin/sh\n{body}\n")).unwrap();
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
        };
        // Answers for the host it is asked about (read from its standard input).
        script(
            "lab",
            r#"read host; [ "$1" = get ] && printf '{"ServerURL":"%s","Username":"u-%s","Secret":"t0ken"}' "$host" "$host""#,
        );
        script(
            "empty",
            "echo 'credentials not found in native keychain'; exit 1",
        );
        script("broken", "echo 'boom' >&2; exit 3");
        script("slow", "sleep 5");
        let config = dir.join("config.json");
        std::fs::write(
            &config,
            r#"{"credHelpers":{"ghcr.io":"lab","quay.io":"broken","slow.io":"slow","bad.io":"../x"},
                "auths":{"ghcr.io":{"auth":"bGFiLWE6czNjcmV0"},"docker.io":{"auth":"bGFiLWE6czNjcmV0"}},
                "credsStore":"empty"}"#,
        )
        .unwrap();
        let helper = |name: &str| dir.join(format!("docker-credential-{name}"));
        let get = |registry: &str| {
            from_docker_config_with(
                &config,
                registry,
                &helper,
                std::time::Duration::from_millis(500),
            )
        };
        // The host's helper wins over its auths entry.
        assert_eq!(
            get("ghcr.io").unwrap(),
            Some(Credentials::new("u-ghcr.io", "t0ken"))
        );
        // No helper for the host: its auths entry.
        assert_eq!(
            get("docker.io").unwrap(),
            Some(Credentials::new("lab-a", "s3cret"))
        );
        // Neither: the store's helper, which has nothing for it.
        assert_eq!(get("other.io").unwrap(), None);
        let e = get("quay.io").unwrap_err().to_string();
        assert!(e.contains("failed") && e.contains("boom"), "{e}");
        let e = get("slow.io").unwrap_err().to_string();
        assert!(e.contains("did not answer within 0.5 s"), "{e}");
        let e = get("bad.io").unwrap_err().to_string();
        assert!(e.contains("is not a credential helper's name"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
