//! What the command-line tests share: running `hymes`, scratch folders, keys.
#![allow(dead_code, clippy::unwrap_used)]

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;

use hymes_tests::workspace_root;

/// What a `hymes` run did.
pub struct Run {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

/// Run the `hymes` binary (nested cargo builds go to `target/fixtures`, compiled code to the
/// cache in [`code_cache`]); it must never panic.
pub fn hymes<S: AsRef<OsStr>>(args: &[S]) -> Run {
    hymes_env(args, &[])
}

/// The compiled-code cache the tests' `hymes` runs share (never the user's own).
pub fn code_cache() -> PathBuf {
    workspace_root().join("target/fixtures/code-cache")
}

/// [`hymes`] with these environment variables set as well.
pub fn hymes_env<S: AsRef<OsStr>>(args: &[S], env: &[(&str, &str)]) -> Run {
    let out = Command::new(env!("CARGO_BIN_EXE_hymes"))
        .args(args)
        .env("CARGO_TARGET_DIR", workspace_root().join("target/fixtures"))
        .env("HYMES_CACHE_DIR", code_cache())
        .envs(env.iter().copied())
        .output()
        .expect("run hymes");
    let run = Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    };
    assert!(
        !run.stderr.contains("panicked"),
        "hymes panicked: {}",
        run.stderr
    );
    run
}

/// A fresh scratch folder `target/fixtures/cli-<group>/<test>-<pid>` (others may run these tests
/// in the same checkout at the same time).
pub fn scratch(group: &str, test: &str) -> PathBuf {
    let dir = workspace_root()
        .join(format!("target/fixtures/cli-{group}"))
        .join(format!("{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `hymes keygen -o dir`: the secret and the public key file.
pub fn keygen(dir: &Path) -> (PathBuf, PathBuf) {
    let run = hymes(&["keygen".as_ref(), "-o".as_ref(), dir.as_os_str()]);
    assert_eq!(run.code, 0, "{}", run.stderr);
    let find = |ext: &str| {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.extension().is_some_and(|e| e == ext))
            .unwrap()
    };
    (find("key"), find("pub"))
}

/// Runs one of the project's setup scripts (`scripts/<script> <args>`) that start a service for a
/// test and print its address last: that line, or `None` when the script exits 3 (it cannot
/// install or run the service here; the reason is printed, the test skips). Any other failure
/// panics with the script's stderr.
pub fn service_from_script<S: AsRef<OsStr>>(
    script: &str,
    args: &[S],
    what: &str,
) -> Option<String> {
    let out =
        std::process::Command::new(hymes_tests::workspace_root().join("scripts").join(script))
            .args(args)
            .output()
            .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    match out.status.code() {
        Some(0) => {}
        Some(3) => {
            println!("{what} skipped: {}", stderr.trim());
            return None;
        }
        _ => panic!("scripts/{script} failed ({}):\n{stderr}", out.status),
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    Some(
        stdout
            .lines()
            .last()
            .unwrap_or_else(|| panic!("scripts/{script} printed nothing"))
            .trim()
            .to_string(),
    )
}
