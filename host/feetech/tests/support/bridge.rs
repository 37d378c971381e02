//! feetech-cli's STS3215 model on a pseudo-terminal (python/feetech-bridge/bridge.py), for the
//! tests that need a bus. Shared by hymes-feetech's, hymes-robot's and the CLI's tests
//! (`#[path]`-included).
//!
//! `scripts/test` makes the venv (scripts/setup-feetech) and sets HYMES_FEETECH=1. Without it a
//! test that needs the bridge says it was skipped and why; with it, a bridge that cannot start
//! fails the test.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

/// A running bridge: the pty's path, its control line.
pub struct Bridge {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    /// The pty's slave path, what a client opens.
    pub pty: String,
    /// The venv's python (feetech-cli and scservo_sdk installed).
    pub python: PathBuf,
}

/// The repository's root.
pub fn repo_root() -> PathBuf {
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    while !dir.join("python/feetech-bridge/bridge.py").is_file() {
        assert!(
            dir.pop(),
            "cannot find python/feetech-bridge above the crate"
        );
    }
    dir
}

/// The venv's python: scripts/setup-feetech's last stdout line (it installs nothing once cached).
pub fn venv_python() -> PathBuf {
    let root = repo_root();
    let out = Command::new(root.join("scripts/setup-feetech"))
        .output()
        .expect("HYMES_FEETECH=1 but scripts/setup-feetech cannot run");
    assert!(
        out.status.success(),
        "HYMES_FEETECH=1 but scripts/setup-feetech failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    PathBuf::from(
        text.lines()
            .last()
            .expect("setup-feetech prints the venv's python")
            .trim(),
    )
}

/// Starts a bridge with servos `ids`, or None (printing why) when HYMES_FEETECH is not 1.
/// Panics when HYMES_FEETECH=1 and the bridge cannot start.
pub fn start(test: &str, ids: &[u8]) -> Option<Bridge> {
    if std::env::var("HYMES_FEETECH").as_deref() != Ok("1") {
        println!(
            "{test}: skipped: HYMES_FEETECH is not 1 (scripts/test sets it once \
             scripts/setup-feetech has made the venv with feetech-cli's STS3215 simulator)"
        );
        return None;
    }
    let python = venv_python();
    let ids: Vec<String> = ids.iter().map(u8::to_string).collect();
    let mut child = Command::new(&python)
        .arg("-u")
        .arg(repo_root().join("python/feetech-bridge/bridge.py"))
        .args(["--ids", &ids.join(",")])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("HYMES_FEETECH=1 but the bridge cannot start");
    let stdin = child.stdin.take().unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    stdout
        .read_line(&mut first)
        .expect("the bridge's first line");
    let pty = first
        .trim()
        .strip_prefix("pty ")
        .unwrap_or_else(|| panic!("HYMES_FEETECH=1 but the bridge did not start: {first:?}"))
        .to_string();
    assert!(
        Path::new(&pty).exists(),
        "the bridge's pty {pty} does not exist"
    );
    Some(Bridge {
        child,
        stdin,
        stdout,
        pty,
        python,
    })
}

impl Bridge {
    /// Sends a control line (`silent`, `answer`, `corrupt N`, `set ID NAME V`) and waits until
    /// the bridge has applied it.
    pub fn control(&mut self, line: &str) {
        writeln!(self.stdin, "{line}").unwrap();
        self.stdin.flush().unwrap();
        let mut ack = String::new();
        self.stdout.read_line(&mut ack).unwrap();
        assert_eq!(
            ack.trim(),
            format!("ok {line}"),
            "the bridge refused {line:?}"
        );
    }

    /// Runs a python snippet with the venv's python, the pty's path as `sys.argv[1]`; its stdout.
    pub fn python(&self, code: &str) -> String {
        let out = Command::new(&self.python)
            .args(["-c", code, &self.pty])
            .output()
            .expect("the venv's python runs");
        assert!(
            out.status.success(),
            "the python snippet failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "quit");
        let _ = self.stdin.flush();
        let started = std::time::Instant::now();
        while started.elapsed() < std::time::Duration::from_secs(2) {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
