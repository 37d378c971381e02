//! `hymes push`, `pull`, `lineage` and `--program oci://...` against a real registry (Debian's
//! docker-registry, started by `scripts/setup-registry` for this test process and stopped when it
//! exits). Skipped, saying why, only when the registry cannot be installed here.

#![allow(clippy::unwrap_used)]

mod support;

use std::path::{Path, PathBuf};

use hymes_tests::{fixtures, workspace_root};
use support::{Run, keygen, service_from_script};

/// The registry's address, or `None` (reason printed) when it cannot be installed.
fn registry(dir: &Path) -> Option<String> {
    let pid = std::process::id().to_string();
    service_from_script(
        "setup-registry",
        &[dir.as_os_str(), pid.as_ref()],
        "registry tests",
    )
}

fn hymes(args: &[&str], cache: &Path) -> Run {
    support::hymes_env(args, &[("HYMES_CACHE_DIR", cache.to_str().unwrap())])
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn lab_a_pushes_lab_b_pulls_checks_and_locks() {
    let dir = support::scratch("registry", "two-labs");
    let Some(address) = registry(&dir.join("registry")) else {
        return;
    };
    let cache = dir.join("cache");
    let (lab_a, other) = (dir.join("lab-a"), dir.join("other"));
    let (secret, _public) = keygen(&lab_a);
    keygen(&other);
    let trusted = dir.join("trusted");
    std::fs::create_dir_all(&trusted).unwrap();
    for entry in std::fs::read_dir(&lab_a).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "pub") {
            std::fs::copy(&p, trusted.join(p.file_name().unwrap())).unwrap();
        }
    }
    let manifest = workspace_root().join("host/artifact/m.example.toml");
    let (packed, signed): (PathBuf, PathBuf) = (dir.join("a.wasm"), dir.join("a.signed.wasm"));
    let counting = fixtures().path("counting");
    let run = hymes(
        &[
            "pack",
            path(&counting),
            "--manifest",
            path(&manifest),
            "-o",
            path(&packed),
        ],
        &cache,
    );
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let run = hymes(
        &[
            "sign",
            path(&packed),
            "--key",
            path(&secret),
            "-o",
            path(&signed),
        ],
        &cache,
    );
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);

    // Lab A pushes: the tag is the manifest's version.
    let repo = format!("oci://{address}/lab-a/press-n");
    let run = hymes(&["push", path(&signed), &repo], &cache);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    assert!(
        run.stdout
            .starts_with(&format!("pushed {repo}:1.2.0@sha256:")),
        "{}",
        run.stdout
    );
    let pinned = run
        .stdout
        .lines()
        .next()
        .unwrap()
        .trim_start_matches("pushed ")
        .to_string();

    // Lab B pulls by tag, verified and locked.
    let tagged = format!("{repo}:1.2.0");
    let (out, lock) = (dir.join("pulled.wasm"), dir.join("hymes.lock"));
    let run = hymes(
        &[
            "pull",
            &tagged,
            "-o",
            path(&out),
            "--trust",
            path(&trusted),
            "--lock",
            path(&lock),
        ],
        &cache,
    );
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    assert!(
        run.stdout.contains(&format!("pulled {pinned}")),
        "{}",
        run.stdout
    );
    assert!(
        run.stdout.contains("signed by trusted key"),
        "{}",
        run.stdout
    );
    assert_eq!(
        std::fs::read(&out).unwrap(),
        std::fs::read(&signed).unwrap()
    );

    // `--program`-style loading: check by tag prints the resolved digest, under the lock.
    let run = hymes(
        &[
            "check",
            &tagged,
            "--trust",
            path(&trusted),
            "--locked",
            path(&lock),
        ],
        &cache,
    );
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    assert!(
        run.stderr
            .contains(&format!("resolved {tagged} to sha256:")),
        "{}",
        run.stderr
    );
    assert!(run.stdout.contains("trusted"), "{}", run.stdout);
    // By digest, from the cache.
    let run = hymes(&["check", &pinned, "--trust", path(&trusted)], &cache);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);

    // A key lab B does not trust is refused before compiling.
    let run = hymes(&["check", &tagged, "--trust", path(&other)], &cache);
    assert_eq!(run.code, 1, "{}{}", run.stdout, run.stderr);
    assert!(run.stdout.contains("untrusted"), "{}", run.stdout);

    // The tag moves (a re-signed artifact): `--locked` refuses it.
    let resigned = dir.join("b.signed.wasm");
    let other_secret = std::fs::read_dir(&other)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "key"))
        .unwrap();
    let run = hymes(
        &[
            "sign",
            path(&signed),
            "--key",
            path(&other_secret),
            "-o",
            path(&resigned),
        ],
        &cache,
    );
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let run = hymes(&["push", path(&resigned), &tagged], &cache);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let run = hymes(
        &[
            "check",
            &tagged,
            "--trust",
            path(&trusted),
            "--locked",
            path(&lock),
        ],
        &cache,
    );
    assert_eq!(run.code, 2, "{}{}", run.stdout, run.stderr);
    assert!(
        run.stderr.contains("but the lock file pins"),
        "{}",
        run.stderr
    );

    // Lineage of one generation (its parent is not in the repository).
    let run = hymes(&["lineage", &tagged, "--trust", path(&trusted)], &cache);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    assert!(
        run.stdout.contains("agent:code-editor from 2 trace(s)"),
        "{}",
        run.stdout
    );
    assert!(
        run.stdout.contains("not in lab-a/press-n"),
        "{}",
        run.stdout
    );

    // Bad references: one line naming what is wrong, exit 2.
    for (reference, expected) in [
        ("https://x/y:1", "unknown scheme `https`"),
        (&*format!("oci://{address}/Bad:1"), "repository component"),
        (
            &*format!("oci://{address}/lab-a/press-n:0.0.0"),
            "tag \"0.0.0\" not found",
        ),
    ] {
        let run = hymes(&["pull", reference, "-o", path(&out)], &cache);
        assert_eq!(run.code, 2, "{reference}: {}{}", run.stdout, run.stderr);
        assert!(run.stderr.contains(expected), "{reference}: {}", run.stderr);
    }
}
