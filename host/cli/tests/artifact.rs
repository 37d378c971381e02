//! The artifact commands as a CI job runs them: keygen, pack, sign, verify, `check --trust`, each
//! refusal with its exit code and line, and the golden output of `inspect`.
//!
//! The golden file is `tests/snapshots/inspect.txt`; after an intended change of `inspect`'s
//! output, bless it with `HYMES_BLESS=1 cargo test -p hymes --test artifact` and review the diff.

#![allow(clippy::unwrap_used)]

mod support;

use std::path::{Path, PathBuf};

use hymes_tests::{fixtures, workspace_root};
use support::{Run, keygen};

/// A fixed signing key (the key file format is one documented line), so the golden is stable.
const TEST_KEY: &str =
    "hymes-ed25519-secret 0101010101010101010101010101010101010101010101010101010101010101\n";

/// Write the test's secret key, private as `hymes sign` wants it.
fn write_key(path: &Path) {
    std::fs::write(path, TEST_KEY).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
}

fn scratch(test: &str) -> PathBuf {
    support::scratch("artifact", test)
}

fn hymes(args: &[&Path]) -> Run {
    support::hymes(args)
}

/// Pack the example program with the documented example manifest.
fn pack(dir: &Path) -> PathBuf {
    let out = dir.join("a.wasm");
    pack_with(&workspace_root().join("host/artifact/m.example.toml"), &out);
    out
}

/// Pack the example program with `manifest` to `out`.
fn pack_with(manifest: &Path, out: &Path) {
    let run = hymes(&[
        "pack".as_ref(),
        &fixtures().path("counting"),
        "--manifest".as_ref(),
        manifest,
        "-o".as_ref(),
        out,
    ]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
}

fn sign(artifact: &Path, key: &Path, out: &Path) {
    let run = hymes(&[
        "sign".as_ref(),
        artifact,
        "--key".as_ref(),
        key,
        "-o".as_ref(),
        out,
    ]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
}

#[test]
fn keygen_pack_sign_verify_and_check_with_trust() {
    let dir = scratch("flow");
    let keys = dir.join("keys");
    let (key, public) = keygen(&keys);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&key).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600);
    }
    let trust = dir.join("trust");
    std::fs::create_dir_all(&trust).unwrap();
    std::fs::copy(&public, trust.join(public.file_name().unwrap())).unwrap();

    let artifact = pack(&dir);
    let signed = dir.join("signed.wasm");
    sign(&artifact, &key, &signed);

    let run = hymes(&["verify".as_ref(), &signed, "--trust".as_ref(), &trust]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    assert!(
        run.stdout.starts_with("ok: press-n 1.2.0 sha256:"),
        "{}",
        run.stdout
    );

    let run = hymes(&["check".as_ref(), &signed, "--trust".as_ref(), &trust]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    assert!(
        run.stdout.starts_with("trusted    sha256:"),
        "{}",
        run.stdout
    );
    assert!(
        run.stdout.contains("interface  hymes:program@0.3.0"),
        "{}",
        run.stdout
    );

    // Unsigned: refused before loading, by check and by verify.
    for command in ["check", "verify"] {
        let run = hymes(&[command.as_ref(), &artifact, "--trust".as_ref(), &trust]);
        assert_eq!(run.code, 1, "{command}: {}", run.stdout);
        assert_eq!(run.stdout.lines().count(), 1, "{}", run.stdout);
        assert!(run.stdout.contains(": unsigned: "), "{}", run.stdout);
    }

    // Signed by a key the trust directory does not hold.
    let (other, _) = keygen(&dir.join("other-keys"));
    let stranger = dir.join("stranger.wasm");
    sign(&artifact, &other, &stranger);
    let run = hymes(&["verify".as_ref(), &stranger, "--trust".as_ref(), &trust]);
    assert_eq!(run.code, 1);
    assert!(
        run.stdout.contains(": untrusted: signed only by key(s) "),
        "{}",
        run.stdout
    );

    // A flipped byte in the code.
    let mut bytes = std::fs::read(&signed).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x80;
    let tampered = dir.join("tampered.wasm");
    std::fs::write(&tampered, bytes).unwrap();
    let run = hymes(&["check".as_ref(), &tampered, "--trust".as_ref(), &trust]);
    assert_eq!(run.code, 1);
    assert!(
        run.stdout
            .contains(": tampered: none of the 1 signature(s)"),
        "{}",
        run.stdout
    );

    // Garbage, and an input that cannot be read.
    let garbage = dir.join("garbage.wasm");
    std::fs::write(&garbage, b"definitely not wasm").unwrap();
    let run = hymes(&["verify".as_ref(), &garbage, "--trust".as_ref(), &trust]);
    assert_eq!(run.code, 1);
    assert!(
        run.stdout.contains("malformed: not a WebAssembly file"),
        "{}",
        run.stdout
    );
    let run = hymes(&[
        "verify".as_ref(),
        &dir.join("missing.wasm"),
        "--trust".as_ref(),
        &trust,
    ]);
    assert_eq!(run.code, 2);
    assert!(run.stderr.contains("cannot read"), "{}", run.stderr);
    let run = hymes(&[
        "verify".as_ref(),
        &signed,
        "--trust".as_ref(),
        &dir.join("no-keys"),
    ]);
    assert_eq!(run.code, 2, "{}", run.stderr);
}

#[test]
fn pack_refuses_a_manifest_naming_another_interface() {
    let dir = scratch("wrong-interface");
    let text = std::fs::read_to_string(workspace_root().join("host/artifact/m.example.toml"))
        .unwrap()
        .replace("interface = \"0.3.0\"", "interface = \"0.1.0\"");
    let manifest = dir.join("m.toml");
    std::fs::write(&manifest, text).unwrap();
    let out = dir.join("a.wasm");
    let run = hymes(&[
        "pack".as_ref(),
        &fixtures().path("counting"),
        "--manifest".as_ref(),
        &manifest,
        "-o".as_ref(),
        &out,
    ]);
    assert_eq!(run.code, 1, "{}", run.stdout);
    assert!(
        run.stdout.contains(
            "interface mismatch: the manifest says hymes:program@0.1.0, the component exports \
             hymes:program@0.3.0"
        ),
        "{}",
        run.stdout
    );
    assert!(!out.exists());
}

#[test]
fn bench_program_runs_an_artifact_on_the_tasks_its_manifest_names() {
    let dir = scratch("bench-manifest");
    let example =
        std::fs::read_to_string(workspace_root().join("host/artifact/m.example.toml")).unwrap();
    let packed = |name: &str, tasks: &str| {
        let manifest = dir.join(format!("{name}.toml"));
        std::fs::write(
            &manifest,
            example.replace(r#"tasks = ["press-button-n", "pour-n"]"#, tasks),
        )
        .unwrap();
        let out = dir.join(format!("{name}.wasm"));
        pack_with(&manifest, &out);
        out
    };
    // No --tasks: the manifest's two tasks (one of the main table, one real-robot analogue), in
    // the table's order, each with the artifact as its program. Development seeds.
    let artifact = packed(
        "two",
        r#"tasks = ["real-button-count", "count-butter-pour-drainer"]"#,
    );
    let report = dir.join("bench.json");
    let run = hymes(&[
        "bench".as_ref(),
        "--program".as_ref(),
        &artifact,
        "--episodes".as_ref(),
        "1".as_ref(),
        "--seed".as_ref(),
        "20300".as_ref(),
        "--arms".as_ref(),
        "hymes".as_ref(),
        "--quiet".as_ref(),
        "--report".as_ref(),
        &report,
    ]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let tasks: Vec<(String, String)> = report["protocol"]["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["id"].as_str().unwrap().to_string(),
                t["program"]["name"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    assert_eq!(
        tasks,
        [
            (
                "count-butter-pour-drainer".to_string(),
                "two.wasm".to_string()
            ),
            ("real-button-count".to_string(), "two.wasm".to_string()),
        ]
    );
    // A manifest naming no arena task: refused, saying so and how to name tasks instead.
    let artifact = packed("none", r#"tasks = ["juggle-n"]"#);
    let run = hymes(&["bench".as_ref(), "--program".as_ref(), &artifact]);
    assert_eq!(run.code, 2, "{}{}", run.stdout, run.stderr);
    assert!(
        run.stderr.contains("[juggle-n] name no arena task") && run.stderr.contains("--tasks"),
        "{}",
        run.stderr
    );
}

#[cfg(unix)]
#[test]
fn pack_loads_the_program_through_the_users_code_cache() {
    use std::os::unix::fs::MetadataExt;

    let dir = scratch("pack-cache");
    let cache = dir.join("cache");
    // Each entry with its inode: a hit touches an entry (the cache evicts the least recently
    // used), a write renames a new file into place.
    let entries = || -> Vec<(PathBuf, u64)> {
        let mut found = Vec::new();
        let mut todo = vec![cache.clone()];
        while let Some(folder) = todo.pop() {
            for entry in std::fs::read_dir(&folder).into_iter().flatten() {
                let entry = entry.unwrap();
                let meta = entry.metadata().unwrap();
                if meta.is_dir() {
                    todo.push(entry.path());
                } else {
                    found.push((entry.path(), meta.ino()));
                }
            }
        }
        found
    };
    let manifest = workspace_root().join("host/artifact/m.example.toml");
    let pack_once = |out: &str| {
        let run = support::hymes_env(
            &[
                "pack".as_ref(),
                fixtures().path("counting").as_os_str(),
                "--manifest".as_ref(),
                manifest.as_os_str(),
                "-o".as_ref(),
                dir.join(out).as_os_str(),
            ],
            &[("HYMES_CACHE_DIR", cache.to_str().unwrap())],
        );
        assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    };
    // The first pack compiles the component into the cache, the second finds it there (the
    // same file, not written again).
    pack_once("a.wasm");
    let first = entries();
    assert_eq!(first.len(), 1, "{first:?}");
    pack_once("b.wasm");
    assert_eq!(entries(), first);
}

#[test]
fn inspect_output_matches_the_golden_file() {
    let dir = scratch("golden");
    let key = dir.join("test.key");
    write_key(&key);
    let signed = dir.join("signed.wasm");
    sign(&pack(&dir), &key, &signed);
    let run = hymes(&["inspect".as_ref(), &signed]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);

    // The digest depends on the compiled code (the toolchain); check its form, keep it out.
    let mut lines = Vec::new();
    for line in run.stdout.lines() {
        match line.strip_prefix("digest     sha256:") {
            Some(hex) => {
                assert_eq!(hex.len(), 64, "{line}");
                assert!(hex.bytes().all(|b| b.is_ascii_hexdigit()), "{line}");
                lines.push("digest     sha256:<redacted>".to_string());
            }
            None => lines.push(line.to_string()),
        }
    }
    let actual = lines.join("\n") + "\n";
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/snapshots/inspect.txt");
    if std::env::var_os("HYMES_BLESS").is_some() {
        std::fs::create_dir_all(golden.parent().unwrap()).unwrap();
        std::fs::write(&golden, &actual).unwrap();
    }
    let expected = std::fs::read_to_string(&golden).unwrap_or_default();
    assert_eq!(
        actual, expected,
        "inspect output changed; if intended, bless it with HYMES_BLESS=1"
    );

    let run = hymes(&["inspect".as_ref(), &signed, "--json".as_ref()]);
    assert_eq!(run.code, 0);
    let json: serde_json::Value = serde_json::from_str(&run.stdout).unwrap();
    assert_eq!(json["manifest"]["name"], "press-n");
    assert_eq!(json["component"]["interface"], "0.3.0");
    assert_eq!(json["signatures"][0]["verifies"], true);
    assert!(json["digest"].as_str().unwrap().starts_with("sha256:"));
}

#[test]
fn inspect_and_sign_say_what_is_not_an_artifact() {
    let dir = scratch("not-an-artifact");
    let plain = fixtures().path("counting");
    let run = hymes(&["inspect".as_ref(), &plain]);
    assert_eq!(run.code, 0, "{}", run.stdout);
    assert!(
        run.stdout.starts_with("manifest   none (not packed)\n"),
        "{}",
        run.stdout
    );
    assert!(run.stdout.contains("signatures 0\n"), "{}", run.stdout);

    let key = dir.join("test.key");
    write_key(&key);
    let out = dir.join("signed.wasm");
    let run = hymes(&[
        "sign".as_ref(),
        &plain,
        "--key".as_ref(),
        &key,
        "-o".as_ref(),
        &out,
    ]);
    assert_eq!(run.code, 1, "{}", run.stdout);
    assert!(
        run.stdout.contains("no `hymes:manifest` section"),
        "{}",
        run.stdout
    );

    let garbage = dir.join("garbage.wasm");
    std::fs::write(&garbage, b"\0asm\x0d\x00\x01\x00\x00\x05").unwrap();
    let run = hymes(&["inspect".as_ref(), &garbage]);
    assert_eq!(run.code, 1, "{}", run.stdout);
    assert!(run.stdout.contains("truncated"), "{}", run.stdout);

    // Private, so that what is refused is its text.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&garbage, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    let run = hymes(&[
        "sign".as_ref(),
        &plain,
        "--key".as_ref(),
        &garbage,
        "-o".as_ref(),
        &out,
    ]);
    assert_eq!(
        run.code, 2,
        "a key that is not one cannot run: {}",
        run.stderr
    );
    assert!(
        run.stderr
            .contains("expected one line `hymes-ed25519-secret"),
        "{}",
        run.stderr
    );
}
