//! Test support shared by the workspace's integration tests: builds the hostile fixtures
//! (`tests/fixtures`) and the example programs (`plugins/`) for wasm32-wasip2, once per test
//! process, into `target/fixtures` (its own target dir, so it never waits on the outer cargo's lock).
//!
//! Support code for tests: a failed build panics with cargo's exit status; cargo's own output
//! (inherited) says why.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// Built components by name: `loop` for `tests/fixtures/loop`, `counting`, `observe-pick` and `lift` for
/// their crates in `plugins/`.
#[derive(Debug)]
pub struct Fixtures {
    dir: PathBuf,
}

impl Fixtures {
    /// Path of a built component.
    pub fn path(&self, name: &str) -> PathBuf {
        let file = match name {
            "counting" | "observe-pick" | "lift" => {
                format!("hymes_plugin_{}", name.replace('-', "_"))
            }
            other => format!("hostile_{}", other.replace('-', "_")),
        };
        self.dir.join(format!("{file}.wasm"))
    }

    /// Bytes of a built component.
    pub fn bytes(&self, name: &str) -> Vec<u8> {
        let path = self.path(name);
        std::fs::read(&path)
            .unwrap_or_else(|e| panic!("cannot read fixture {}: {e}", path.display()))
    }
}

/// Build every fixture (once per process) and return where they are.
pub fn fixtures() -> &'static Fixtures {
    static BUILT: OnceLock<Fixtures> = OnceLock::new();
    BUILT.get_or_init(|| {
        let root = workspace_root();
        let target = root.join("target/fixtures");
        cargo_wasm(
            &root,
            &["--manifest-path", "tests/fixtures/Cargo.toml"],
            &target,
        );
        cargo_wasm(&root, &["--manifest-path", "plugins/Cargo.toml"], &target);
        Fixtures {
            dir: target.join("wasm32-wasip2/release"),
        }
    })
}

fn cargo_wasm(root: &Path, args: &[&str], target: &Path) {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .current_dir(root)
        .args(["build", "--release", "--target", "wasm32-wasip2", "--quiet"])
        .args(args)
        .env("CARGO_TARGET_DIR", target)
        .env("CARGO_PROFILE_RELEASE_DEBUG", "false")
        .status()
        .unwrap_or_else(|e| panic!("cannot run cargo: {e}"));
    assert!(
        status.success(),
        "building fixtures {args:?} failed ({status}); is the wasm32-wasip2 target installed? \
         (`rustup target add wasm32-wasip2`)"
    );
}

/// A local TLS server's side for the HTTPS clients' tests: the test CA in `tests/tls` signed a
/// certificate for `localhost` and `127.0.0.1`.
pub mod tls {
    use std::net::TcpStream;
    use std::path::PathBuf;
    use std::sync::Arc;

    use rustls::pki_types::pem::PemObject;
    use rustls::pki_types::{CertificateDer, PrivateKeyDer};

    /// The test CA's certificate (PEM): what a client trusts to reach the test server.
    pub fn ca_file() -> PathBuf {
        super::workspace_root().join("tests/tls/ca.pem")
    }

    /// The server's configuration: its certificate for localhost and 127.0.0.1.
    pub fn server_config() -> Arc<rustls::ServerConfig> {
        #[allow(deprecated)]
        let _ = rustls::crypto::ring::default_provider().install_default();
        let dir = super::workspace_root().join("tests/tls");
        let certs: Vec<CertificateDer<'static>> =
            CertificateDer::pem_file_iter(dir.join("localhost.pem"))
                .expect("the test certificate")
                .collect::<Result<_, _>>()
                .expect("the test certificate parses");
        let key = PrivateKeyDer::from_pem_file(dir.join("localhost.key")).expect("the test key");
        #[allow(deprecated)]
        let builder = rustls::ServerConfig::builder();
        Arc::new(
            builder
                .with_no_client_auth()
                .with_single_cert(certs, key)
                .expect("a server configuration"),
        )
    }

    /// `stream` as the TLS server's end (the handshake runs on the first read or write).
    pub fn accept(stream: TcpStream) -> rustls::StreamOwned<rustls::ServerConnection, TcpStream> {
        let connection =
            rustls::ServerConnection::new(server_config()).expect("a server connection");
        rustls::StreamOwned::new(connection, stream)
    }
}

/// `scripts/serve-vla ARGS --port 0` (LeRobot's VLA behind the velocity protocol), killed when
/// dropped; `url` is the address its first line names.
#[derive(Debug)]
pub struct VlaServer {
    child: std::process::Child,
    pub url: String,
}

impl VlaServer {
    /// Starts it and waits (3 minutes at most: a first start loads torch) for its address.
    pub fn start(args: &[&str]) -> VlaServer {
        use std::io::BufRead;
        let mut child = Command::new(workspace_root().join("scripts/serve-vla"))
            .args(args)
            .args(["--port", "0"])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("scripts/serve-vla starts");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = std::io::BufReader::new(stdout).read_line(&mut line);
            let _ = tx.send(line);
        });
        // Killed on the way out whatever happens next.
        let mut server = VlaServer {
            child,
            url: String::new(),
        };
        let line = rx
            .recv_timeout(std::time::Duration::from_secs(180))
            .expect("the VLA server says where it listens within 3 minutes");
        server.url = line
            .trim()
            .strip_prefix("listening on ")
            .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
            .to_string();
        server
    }
}

impl Drop for VlaServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Waits for `child` at most `limit`; past it, kills it and panics naming `what`.
pub fn wait_within(
    child: &mut std::process::Child,
    limit: std::time::Duration,
    what: &str,
) -> std::process::ExitStatus {
    let deadline = std::time::Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            return status;
        }
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} ran over {limit:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
}
