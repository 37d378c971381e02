//! The HTTP clients' common ground (the VLM client here, `hymes learn`'s chat agent): which URLs a
//! secret may travel to, and an agent that speaks TLS.
//!
//! - `https://` anywhere (rustls with ring; Mozilla's roots, or only the roots of a PEM file a
//!   lab names for its private CA, `HYMES_CA_FILE`);
//! - plain `http://` only to this machine (`localhost`, `127.0.0.0/8`, `::1`): a bearer key or a
//!   camera frame sent in the clear to another host is readable on the way.

use std::net::IpAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

/// The variable naming a PEM file of root certificates to trust instead of Mozilla's.
pub const CA_FILE_VAR: &str = "HYMES_CA_FILE";

/// Why a URL or a CA file cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HttpsError {
    #[error("{url:?} is not http(s)://host[:port][/path]")]
    Url { url: String },
    #[error(
        "{url:?} is plain http:// to {host}, another machine: use https:// (an api key or a frame \
         would travel readable), or a loopback address"
    )]
    Plain { url: String, host: String },
    #[error("{url:?} uses {scheme}://: only https:// (and http:// on this machine) are spoken")]
    Scheme { url: String, scheme: String },
    #[error("the CA file {}: {reason}", .path.display())]
    CaFile { path: PathBuf, reason: String },
}

/// The host of `url` (no userinfo, no port, IPv6 without brackets).
fn host_of(rest: &str) -> Option<String> {
    let authority = rest.split(['/', '?', '#']).next()?;
    if authority.is_empty() || authority.contains('@') || authority.contains(char::is_whitespace) {
        return None;
    }
    if let Some(v6) = authority.strip_prefix('[') {
        return v6.split(']').next().map(str::to_string);
    }
    Some(authority.split(':').next()?.to_string())
}

/// Whether `host` is this machine.
fn loopback(host: &str) -> bool {
    host.eq_ignore_ascii_case("localhost")
        || host.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// `url` if a client may send a secret there: `https://`, or `http://` to this machine.
pub fn check_url(url: &str) -> Result<(), HttpsError> {
    let bad = || HttpsError::Url { url: url.into() };
    let (scheme, rest) = url.split_once("://").ok_or_else(bad)?;
    let host = host_of(rest).ok_or_else(bad)?;
    if scheme.eq_ignore_ascii_case("https") {
        return Ok(());
    }
    if !scheme.eq_ignore_ascii_case("http") {
        return Err(HttpsError::Scheme {
            url: url.into(),
            scheme: scheme.into(),
        });
    }
    if loopback(&host) {
        Ok(())
    } else {
        Err(HttpsError::Plain {
            url: url.into(),
            host,
        })
    }
}

/// The roots in the PEM file `path`.
pub fn load_roots(path: &Path) -> Result<Vec<ureq::tls::Certificate<'static>>, HttpsError> {
    let failed = |reason: String| HttpsError::CaFile {
        path: path.to_path_buf(),
        reason,
    };
    let pem = std::fs::read(path).map_err(|e| failed(e.to_string()))?;
    let mut roots = Vec::new();
    for item in ureq::tls::parse_pem(&pem) {
        match item.map_err(|e| failed(format!("not PEM: {e}")))? {
            ureq::tls::PemItem::Certificate(c) => roots.push(c),
            _ => continue,
        }
    }
    if roots.is_empty() {
        return Err(failed("no certificate in it".into()));
    }
    Ok(roots)
}

/// A blocking client with `timeout` end to end, statuses as answers (not errors), TLS with
/// Mozilla's roots or only `roots`.
pub fn agent(timeout: Duration, roots: Option<&[ureq::tls::Certificate<'static>]>) -> ureq::Agent {
    // ring as rustls' process-wide provider (ureq is built without one); a second install is a
    // no-op error.
    #[allow(deprecated)]
    let _ = rustls::crypto::ring::default_provider().install_default();
    let roots = match roots {
        Some(r) => ureq::tls::RootCerts::Specific(Arc::new(r.to_vec())),
        None => ureq::tls::RootCerts::WebPki,
    };
    ureq::Agent::config_builder()
        .timeout_global(Some(timeout))
        .http_status_as_error(false)
        .tls_config(
            ureq::tls::TlsConfig::builder()
                .provider(ureq::tls::TlsProvider::Rustls)
                .root_certs(roots)
                .build(),
        )
        .build()
        .new_agent()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn secrets_go_over_https_or_stay_on_this_machine() {
        for ok in [
            "https://api.example.org/v1",
            "https://10.0.0.7:8443/v1",
            "http://127.0.0.1:8000/v1",
            "http://localhost:8080",
            "http://[::1]:9000/v1",
            "http://127.3.4.5/v1",
        ] {
            assert_eq!(check_url(ok), Ok(()), "{ok}");
        }
        for (bad, says) in [
            ("http://gpu-box/v1", "another machine"),
            ("http://10.0.0.7:8000/v1", "another machine"),
            ("http://localhost.evil.example/v1", "another machine"),
            ("http://127.0.0.1@evil.example/v1", "is not http(s)"),
            ("ftp://127.0.0.1/v1", "uses ftp://"),
            ("127.0.0.1:8000", "is not http(s)"),
            ("http://", "is not http(s)"),
        ] {
            let e = check_url(bad).expect_err(bad).to_string();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn a_ca_file_must_hold_a_certificate() {
        let e = load_roots(Path::new("no/such/ca.pem")).unwrap_err();
        assert!(
            e.to_string().starts_with("the CA file no/such/ca.pem: "),
            "{e}"
        );
        let dir = std::env::temp_dir().join(format!("hymes-ca-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let empty = dir.join("empty.pem");
        std::fs::write(&empty, "not a certificate\n").unwrap();
        let e = load_roots(&empty).unwrap_err().to_string();
        assert!(e.contains("no certificate in it"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
