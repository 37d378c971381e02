//! The bundled programs are artifacts embedded in `hymes` (host/eval/bundled/): the embedded
//! ones are plugins/ built by `hymes build` and packed with their manifests, byte for byte, and
//! `hymes bench` and `hymes run` use them from any folder without building anything.
//!
//! After changing a program in plugins/ (or its manifest.toml), repack them with
//! `scripts/pack-bundled` (which runs the first test here with `HYMES_BLESS=1`) and commit
//! host/eval/bundled/.

#![allow(clippy::unwrap_used)]

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;

use hymes_tests::workspace_root;

/// Where plugins/ is copied and built for packing: the same absolute path on every machine.
/// Cargo's crate hashes, and with them the symbols' order and so the component's bytes, depend on
/// the absolute path of the SDK (a path dependency outside the plugins workspace); building at
/// one fixed path (and remapping it, and cargo's home, in the code's paths) makes a fresh build
/// anywhere give the bytes that were embedded.
const BUILD_ROOT: &str = "/tmp/hymes-pack-bundled";

/// Copies `from` into `to` (files and folders, `target` folders left out), keeping modification
/// times so cargo rebuilds only what changed.
fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let (src, dst) = (entry.path(), to.join(entry.file_name()));
        let kind = entry.file_type().unwrap();
        if kind.is_dir() {
            if entry.file_name() != "target" {
                copy_tree(&src, &dst);
            }
        } else if kind.is_file() {
            let same = std::fs::read(&dst).ok() == Some(std::fs::read(&src).unwrap());
            if !same {
                std::fs::copy(&src, &dst).unwrap();
                let modified = std::fs::metadata(&src).unwrap().modified().unwrap();
                std::fs::File::options()
                    .write(true)
                    .open(&dst)
                    .unwrap()
                    .set_modified(modified)
                    .unwrap();
            }
        }
    }
}

/// plugins/ built at [`BUILD_ROOT`] by `hymes build` and packed: `(file, artifact)` in member
/// order.
fn fresh_pack() -> Vec<(String, Vec<u8>)> {
    let root = workspace_root();
    let build = Path::new(BUILD_ROOT);
    std::fs::create_dir_all(build).unwrap();
    // One packing build at a time on this machine (other checkouts run this test too).
    let lock = std::fs::File::create(build.with_extension("lock")).unwrap();
    lock.lock().unwrap();
    let src = build.join("src");
    for file in ["Cargo.toml", "rust-toolchain.toml"] {
        std::fs::create_dir_all(&src).unwrap();
        let (from, to) = (root.join(file), src.join(file));
        if std::fs::read(&to).ok() != Some(std::fs::read(&from).unwrap()) {
            std::fs::copy(&from, &to).unwrap();
        }
    }
    for dir in ["sdk", "wit", "plugins"] {
        copy_tree(&root.join(dir), &src.join(dir));
    }
    let cargo_home = std::env::var_os("CARGO_HOME")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(std::env::var_os("HOME").unwrap()).join(".cargo"));
    let remap = format!(
        "--remap-path-prefix={}=/hymes\x1f--remap-path-prefix={}=/cargo",
        src.display(),
        cargo_home.display()
    );
    let plugins = src.join("plugins");
    let out = build.join("components");
    std::fs::create_dir_all(&out).unwrap();
    let crates = hymes_eval::bundled::plugin_crates(&plugins).unwrap();
    for c in &crates {
        let component = out.join(format!("{}.wasm", c.manifest.name));
        let run = Command::new(env!("CARGO_BIN_EXE_hymes"))
            .arg("build")
            .arg(plugins.join(&c.dir))
            .arg("-o")
            .arg(&component)
            .current_dir(&src)
            .env("CARGO_TARGET_DIR", build.join("target"))
            .env("CARGO_ENCODED_RUSTFLAGS", &remap)
            .env_remove("RUSTFLAGS")
            .output()
            .unwrap();
        assert!(
            run.status.success(),
            "hymes build {}: {}",
            c.dir,
            String::from_utf8_lossy(&run.stderr)
        );
    }
    let packed = hymes_eval::bundled::pack_plugins(&plugins, |c| {
        std::fs::read(out.join(format!("{}.wasm", c.manifest.name))).map_err(|e| e.to_string())
    })
    .unwrap();
    drop(lock);
    packed
}

#[test]
fn the_embedded_programs_are_a_fresh_build_of_plugins() {
    let fresh = fresh_pack();
    let folder = Path::new(env!("CARGO_MANIFEST_DIR")).join("../eval/bundled");
    let bless = std::env::var_os("HYMES_BLESS").is_some();
    if bless {
        for entry in std::fs::read_dir(&folder).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "wasm") {
                std::fs::remove_file(path).unwrap();
            }
        }
        for (file, bytes) in &fresh {
            std::fs::write(folder.join(file), bytes).unwrap();
        }
        println!("packed {} programs into {}", fresh.len(), folder.display());
    }
    let names = |files: Vec<&str>| {
        let mut files: Vec<String> = files.into_iter().map(String::from).collect();
        files.sort();
        files
    };
    let on_disk = names(
        std::fs::read_dir(&folder)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .filter(|f| f.ends_with(".wasm"))
            .collect::<Vec<_>>()
            .iter()
            .map(String::as_str)
            .collect(),
    );
    assert_eq!(
        names(fresh.iter().map(|(f, _)| f.as_str()).collect()),
        on_disk,
        "host/eval/bundled/ is not plugins/ packed: run scripts/pack-bundled"
    );
    for (file, bytes) in &fresh {
        let committed = std::fs::read(folder.join(file)).unwrap();
        if &committed != bytes {
            let manifest = |b: &[u8]| {
                hymes_artifact::Artifact::read(b)
                    .ok()
                    .and_then(|a| a.manifest)
            };
            let what = if manifest(&committed) != manifest(bytes) {
                "its manifest"
            } else {
                "its component"
            };
            panic!(
                "host/eval/bundled/{file} is stale ({what} differs from a fresh build of \
                 plugins/): run scripts/pack-bundled and commit host/eval/bundled/"
            );
        }
        if bless {
            // This binary embeds what was on disk before: the next build embeds these.
            continue;
        }
        // What this binary embeds is what is on disk (cargo rebuilds on a change of either).
        let embedded = hymes_eval::bundled().expect("the embedded programs read");
        let inside = embedded
            .programs()
            .iter()
            .find(|p| &p.file == file)
            .unwrap_or_else(|| panic!("{file} is not embedded: add it to hymes-eval's bundled.rs"));
        assert!(
            &inside.bytes == bytes,
            "the embedded {file} is stale: rebuild"
        );
    }
    if !bless {
        let embedded = hymes_eval::bundled().expect("the embedded programs read");
        assert_eq!(embedded.programs().len(), fresh.len());
    }
}

#[test]
fn every_arena_task_is_served_by_one_bundled_program_with_a_first_draft() {
    let bundled = hymes_eval::bundled().unwrap();
    for task in hymes_arena::registry()
        .iter()
        .chain(&hymes_eval::generalisation_tasks())
    {
        let refined = bundled.serving(task).unwrap();
        assert_eq!(refined.file, format!("{}.wasm", hymes_eval::family(task)));
        let draft = bundled.draft_serving(task).unwrap();
        assert_eq!(Some(draft.digest), refined.manifest.parent);
        assert_eq!(
            draft.file,
            format!("{}-draft.wasm", hymes_eval::family(task))
        );
        assert_eq!(refined.manifest.interface.to_string(), "0.3.0");
    }
}

/// `hymes` run in `dir` with no cargo to call: a command that tried to build would fail.
fn hymes_in(dir: &Path, args: &[&str]) -> support::Run {
    let out = Command::new(env!("CARGO_BIN_EXE_hymes"))
        .args(args)
        .current_dir(dir)
        .env("CARGO", dir.join("no-cargo-here"))
        .env("HYMES_CACHE_DIR", support::code_cache())
        .output()
        .unwrap();
    let run = support::Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    };
    assert!(!run.stderr.contains("panicked"), "{}", run.stderr);
    run
}

#[test]
fn bench_and_run_work_from_a_folder_outside_the_repository() {
    let dir = std::env::temp_dir().join(format!("hymes-outside-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    assert!(!dir.join("plugins").exists());
    // The scripted expert moves the arm: the counting program presses the count.
    let run = hymes_in(
        &dir,
        &[
            "bench",
            "--tasks",
            "real-button-count",
            "--episodes",
            "1",
            "--seed",
            "20000",
            "--arms",
            "hymes",
            "--expert",
            "--quiet",
            "--report",
            "bench.json",
        ],
    );
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    assert!(run.stdout.contains("real-button-count"), "{}", run.stdout);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("bench.json")).unwrap()).unwrap();
    let program = &report["protocol"]["tasks"][0]["program"];
    assert_eq!(program["name"], "counting.wasm", "{report}");
    assert_eq!(report["real"]["overall"]["hymes"]["tsr"], 1.0, "{report}");
    assert!(dir.join("bench.svg").is_file());

    let run = hymes_in(
        &dir,
        &[
            "run",
            "--task",
            "real-button-count",
            "--episodes",
            "1",
            "--seed",
            "20000",
            "--expert",
            "--quiet",
        ],
    );
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    assert!(
        run.stdout.contains("hymes 1 episodes of real-button-count"),
        "{}",
        run.stdout
    );
    std::fs::remove_dir_all(&dir).ok();
}
