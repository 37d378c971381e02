//! Credentials for a registry, found the way docker and its tools find them: the variables
//! `HYMES_REGISTRY_USERNAME` and `HYMES_REGISTRY_PASSWORD` first, else the `auths` entry for the
//! registry in docker's config file (`$DOCKER_CONFIG/config.json`, else `~/.docker/config.json`),
//! whose `auth` is base64 of `user:password` (`docker login` writes it). Credential helpers
//! (`credsStore`, `credHelpers`) are not run. No credentials means anonymous access. The secret is
//! never printed: `Debug` shows the user only.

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

    /// Credentials for `registry` from the environment, then docker's config file.
    pub fn for_registry(registry: &str) -> Result<Option<Credentials>, RegistryError> {
        if let (Ok(user), Ok(password)) = (
            std::env::var("HYMES_REGISTRY_USERNAME"),
            std::env::var("HYMES_REGISTRY_PASSWORD"),
        ) {
            return Ok(Some(Credentials::new(user, password)));
        }
        match docker_config_path() {
            Some(path) if path.exists() => from_docker_config(&path, registry),
            _ => Ok(None),
        }
    }
}

fn docker_config_path() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("DOCKER_CONFIG") {
        return Some(PathBuf::from(dir).join("config.json"));
    }
    std::env::var_os("HOME").map(|home| PathBuf::from(home).join(".docker/config.json"))
}

/// The `auths` entry for `registry` in the docker config file at `path`.
pub fn from_docker_config(
    path: &Path,
    registry: &str,
) -> Result<Option<Credentials>, RegistryError> {
    let bad = |reason: String| RegistryError::Credentials {
        reason: format!("{}: {reason}", path.display()),
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let config: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
    let Some(auths) = config.get("auths").and_then(|a| a.as_object()) else {
        return Ok(None);
    };
    let entry = auths.iter().find(|(key, _)| {
        let key = key
            .trim_start_matches("https://")
            .trim_start_matches("http://");
        key.split('/').next() == Some(registry)
    });
    let Some((_, entry)) = entry else {
        return Ok(None);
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
}
