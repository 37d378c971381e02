//! The `hymes` binary as a user runs it: `build` then `check`, and `check` on every hostile input
//! exits non-zero with one clear line, never a panic.

#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Output};

use hymes_tests::{fixtures, workspace_root};

fn hymes(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hymes"))
        .args(args)
        // Keep nested cargo builds off the outer cargo's target-dir lock.
        .env("CARGO_TARGET_DIR", workspace_root().join("target/fixtures"))
        // Compiled code goes to the tests' own cache, never the user's.
        .env(
            "HYMES_CACHE_DIR",
            workspace_root().join("target/fixtures/code-cache"),
        )
        .output()
        .expect("run hymes")
}

fn check(path: &Path) -> (i32, String, String) {
    let out = hymes(&["check", path.to_str().expect("utf-8 path")]);
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "hymes panicked: {stderr}");
    (out.status.code().unwrap_or(-1), stdout, stderr)
}

#[test]
fn build_then_check_the_example_program() {
    let out_dir = workspace_root().join("target/fixtures/cli");
    std::fs::create_dir_all(&out_dir).unwrap();
    let wasm = out_dir.join("counting.wasm");
    let crate_dir = workspace_root().join("plugins/counting");
    let out = hymes(&[
        "build",
        crate_dir.to_str().unwrap(),
        "-o",
        wasm.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "build failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (code, stdout, _) = check(&wasm);
    assert_eq!(code, 0, "{stdout}");
    assert!(
        stdout.contains("interface  hymes:program@0.3.0"),
        "{stdout}"
    );
    assert!(stdout.contains("plan       3 stages"), "{stdout}");
    for function in ["init", "select", "verify", "update"] {
        assert!(
            stdout.contains(&format!("smoke      {function}")),
            "{stdout}"
        );
    }
}

#[test]
fn check_refuses_each_hostile_fixture_in_one_line() {
    let cases = [
        ("loop", "out of fuel: `init`"),
        ("alloc-bomb", "memory limit: `init`"),
        ("recursion", "stack overflow: `init`"),
        ("panic", "guest panic in `init`: the plan is lost"),
        ("huge-list", "memory limit: `init`"),
        (
            "nan",
            "invalid output from `select`: constraint.terms[0].kind.y: NaN",
        ),
        ("wasi-fs", "forbidden import"),
        ("wasi-sockets", "forbidden import"),
        ("clock", "forbidden import"),
        (
            "other-version",
            "interface mismatch: the program implements hymes:program@9.0.0",
        ),
    ];
    for (name, expected) in cases {
        let (code, stdout, _) = check(&fixtures().path(name));
        assert_eq!(code, 1, "{name}: {stdout}");
        assert_eq!(stdout.lines().count(), 1, "{name}: {stdout}");
        assert!(stdout.contains(expected), "{name}: {stdout}");
    }
}

#[test]
fn check_refuses_random_truncated_and_core_bytes() {
    let dir = workspace_root().join("target/fixtures/cli");
    std::fs::create_dir_all(&dir).unwrap();
    let good = std::fs::read(fixtures().path("counting")).unwrap();
    let random: Vec<u8> = (0u32..5000)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    let inputs: [(&str, Vec<u8>, &str); 4] = [
        ("random.wasm", random, "no \\0asm header"),
        (
            "truncated.wasm",
            good[..good.len() / 2].to_vec(),
            "malformed component",
        ),
        (
            "core.wasm",
            b"\0asm\x01\0\0\0".to_vec(),
            "core WebAssembly module",
        ),
        ("empty.wasm", Vec::new(), "malformed component"),
    ];
    for (file, bytes, expected) in inputs {
        let path = dir.join(file);
        std::fs::write(&path, bytes).unwrap();
        let (code, stdout, _) = check(&path);
        assert_eq!(code, 1, "{file}: {stdout}");
        assert_eq!(stdout.lines().count(), 1, "{file}: {stdout}");
        assert!(stdout.contains(expected), "{file}: {stdout}");
    }
}

#[test]
fn check_prints_a_twenty_megabyte_error_string_cut_and_escaped() {
    let path = fixtures().path("oversize");
    // Room for the program to build its 20 MB string, in memory, fuel and time (the 200 ms
    // default deadline is about this machine's speed: under load the string took longer).
    let out = hymes(&[
        "check",
        path.to_str().unwrap(),
        "--instruction",
        "error",
        "--memory-mib",
        "256",
        "--fuel",
        "2000000000",
        "--deadline-ms",
        "20000",
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    // A declined smoke `init` is not a failure of the program: `check` says so and exits 0.
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(stdout.len() < 4096, "{} bytes", stdout.len());
    let declined = stdout
        .lines()
        .find(|l| l.starts_with("smoke      init declined"))
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(
        declined.starts_with(
            "smoke      init declined \"error\": \\u{3a}:error file=src/lib.rs,line=1::the robot"
        ),
        "{declined}"
    );
    assert!(declined.contains(" bytes cut)"), "{declined}");
    for line in stdout.lines() {
        assert!(!line.chars().any(char::is_control), "{line:?}");
        assert!(!line.trim_start().starts_with("::"), "{line:?}");
    }
    assert!(
        out.stderr.len() < 2048,
        "{} bytes on stderr",
        out.stderr.len()
    );
}

#[test]
fn check_refuses_a_file_past_the_size_limit_without_reading_it() {
    let dir = workspace_root().join("target/fixtures/cli");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("sparse-huge.wasm");
    // A sparse file: 65 MiB long, next to nothing on disk.
    let file = std::fs::File::create(&path).unwrap();
    file.set_len(65 << 20).unwrap();
    let (code, _, stderr) = check(&path);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("68157440 bytes, more than the 67108864-byte limit on a component"),
        "{stderr}"
    );
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn the_compiling_child_compiles_exactly_the_bytes_it_is_given() {
    use std::io::Write;
    let compile = |bytes: &[u8]| {
        let mut child = Command::new(env!("CARGO_BIN_EXE_hymes"))
            .args(["__compile", "-", "--memory-mib", "1024"])
            .stdin(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        child.stdin.take().unwrap().write_all(bytes).unwrap();
        let out = child.wait_with_output().unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let good = std::fs::read(fixtures().path("counting")).unwrap();
    assert_eq!(compile(&good), (Some(0), String::new()));
    // The same bytes cut short: what the child is given is what it judges, not a file.
    let (code, said) = compile(&good[..good.len() / 2]);
    assert_eq!(code, Some(1), "{said}");
    assert!(said.starts_with("malformed component"), "{said}");
}

#[test]
fn check_of_a_missing_file_cannot_run() {
    let (code, _, stderr) = check(Path::new("no/such/program.wasm"));
    assert_eq!(code, 2);
    assert!(
        stderr.contains("cannot read no/such/program.wasm"),
        "{stderr}"
    );
}

#[test]
fn build_of_a_folder_without_a_crate_says_so() {
    let out = hymes(&["build", "no/such/crate", "-o", "x.wasm"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("has no Cargo.toml"));
}

#[test]
fn a_bad_keypoint_noise_is_refused_naming_it() {
    for bad in ["-0.01", "NaN", "inf", "5", "lots"] {
        let out = hymes(&[
            "run",
            "--task",
            "real-button-count",
            "--baseline",
            "--keypoint-noise",
            bad,
        ]);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(bad) && stderr.contains("noise level in metres"),
            "{bad}: {stderr}"
        );
    }
}

#[test]
fn a_bad_detection_rate_is_refused_naming_it() {
    for flag in ["--detection-miss-rate", "--false-sighting-rate"] {
        for bad in ["-0.01", "NaN", "inf", "1.5", "often"] {
            for command in ["run", "bench"] {
                let mut args = vec![command];
                if command == "run" {
                    args.extend(["--task", "real-button-count", "--baseline"]);
                }
                args.extend([flag, bad]);
                let out = hymes(&args);
                assert_eq!(out.status.code(), Some(2), "{command} {flag} {bad}");
                let stderr = String::from_utf8_lossy(&out.stderr);
                assert!(
                    stderr.contains(flag)
                        && stderr.contains(bad)
                        && stderr.contains("not a rate (a number from 0 to 1)"),
                    "{command} {flag} {bad}: {stderr}"
                );
            }
        }
    }
}

#[test]
fn a_bad_guidance_schedule_is_refused_naming_it() {
    for bad in [
        "700,15",
        "700,15,0.4,1",
        "-1,15,0.4",
        "700,NaN,0.4",
        "700,15,1.5",
        "a,b,c",
    ] {
        let out = hymes(&[
            "run",
            "--task",
            "real-button-count",
            "--baseline",
            "--guidance",
            bad,
        ]);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(bad) && stderr.contains("not a guidance schedule"),
            "{bad}: {stderr}"
        );
    }
}

#[test]
fn bench_refuses_an_unknown_arm_naming_the_accepted_ones() {
    for bad in ["pace", "baseline,pace", "Oracle"] {
        let out = hymes(&["bench", "--arms", bad]);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains("unknown arm")
                && stderr
                    .contains("expected baseline, hymes, hymes-prompted, hierarchical or oracle"),
            "{bad}: {stderr}"
        );
    }
}

#[test]
fn run_takes_one_arm() {
    let out = hymes(&[
        "run",
        "--task",
        "real-button-count",
        "--baseline",
        "--oracle",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--baseline") && stderr.contains("--oracle"),
        "{stderr}"
    );
}

#[test]
fn run_takes_an_arm_by_name_and_refuses_to_record_the_memoryless_one() {
    let out = hymes(&[
        "run",
        "--task",
        "real-button-count",
        "--arm",
        "hymes",
        "--baseline",
    ]);
    assert_eq!(out.status.code(), Some(2), "--arm and --baseline together");
    let trace = workspace_root().join("target/fixtures/cli-hierarchical.mcap");
    let out = hymes(&[
        "run",
        "--task",
        "real-button-count",
        "--arm",
        "hierarchical",
        "--expert",
        "--episodes",
        "1",
        "--record",
        trace.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("hierarchical arm cannot be recorded"),
        "{stderr}"
    );
    assert!(!trace.exists(), "nothing was written");
}

#[test]
fn an_oracle_run_says_so_and_its_trace_replays_under_the_oracle() {
    let dir = workspace_root().join("target/fixtures/cli-oracle");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let program = fixtures().path("counting");
    let (trace, report) = (dir.join("oracle.mcap"), dir.join("oracle.json"));
    // The scripted expert moves the arm: no policy session, and every press happens.
    let out = hymes(&[
        "run",
        "--task",
        "real-button-count",
        "--oracle",
        "--expert",
        "--episodes",
        "2",
        "--seed",
        "20000",
        "--quiet",
        "--program",
        program.to_str().unwrap(),
        "--record",
        trace.to_str().unwrap(),
        "--report",
        report.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.starts_with("oracle 2 episodes of real-button-count"),
        "{stdout}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["arm"], "oracle");
    assert_eq!(json["protocol"]["arms"][0]["arm"], "oracle");
    assert_eq!(json["protocol"]["arms"][0]["stage_events"], "oracle");
    for o in json["outcomes"].as_array().unwrap() {
        // every press the arena counted moved the program on
        let presses = o["stages"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| s[0].as_str().unwrap().starts_with("press") && s[1] == true)
            .count();
        let left = o["transitions"].as_array().unwrap().len();
        assert!(presses > 0 && left >= presses, "{o}");
    }
    // The trace says who judged, and replay judges the same way.
    let read = hymes(&[
        "replay",
        trace.to_str().unwrap(),
        "--program",
        program.to_str().unwrap(),
    ]);
    let replayed = String::from_utf8_lossy(&read.stdout);
    assert_eq!(read.status.code(), Some(0), "{replayed}");
    assert!(
        replayed.ends_with("2 of 2 episodes replay the same transitions\n"),
        "{replayed}"
    );
}

/// `hymes check` with the compiled-code cache in `dir` (and the cache's debug lines on stderr).
fn check_cached(program: &Path, dir: &Path, env: &[(&str, &str)]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_hymes"))
        .args(["check", program.to_str().unwrap()])
        .env("HYMES_CACHE_DIR", dir)
        .env("HYMES_LOG", "warn,hymes_runtime::cache=debug")
        .envs(env.iter().copied())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "hymes panicked: {stderr}");
    (out.status.code().unwrap_or(-1), stderr)
}

fn entries(dir: &Path) -> usize {
    std::fs::read_dir(dir).map_or(0, |d| d.count())
}

#[test]
fn a_second_check_loads_the_compiled_code_from_the_cache() {
    let dir = workspace_root().join(format!(
        "target/fixtures/cli-cache/hit-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    let program = fixtures().path("counting");
    // First: a miss, compiled once (in the child), loaded from the entry it wrote.
    let (code, stderr) = check_cached(&program, &dir, &[]);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(stderr.matches("code cache miss").count(), 1, "{stderr}");
    assert_eq!(stderr.matches("code cache hit").count(), 1, "{stderr}");
    assert_eq!(entries(&dir), 1);
    // Second: a hit, nothing compiled.
    let (code, stderr) = check_cached(&program, &dir, &[]);
    assert_eq!(code, 0, "{stderr}");
    assert!(!stderr.contains("code cache miss"), "{stderr}");
    assert_eq!(stderr.matches("code cache hit").count(), 1, "{stderr}");
    // Turned off: the user's cache is left alone (the child's code travels through a private
    // temporary one).
    let other = dir.join("off");
    let (code, stderr) = check_cached(&program, &other, &[("HYMES_NO_CACHE", "1")]);
    assert_eq!(code, 0, "{stderr}");
    assert!(!other.exists());
}

#[cfg(unix)]
#[test]
fn a_cache_others_can_write_is_refused_and_the_program_still_loads() {
    use std::os::unix::fs::PermissionsExt;
    let dir = workspace_root().join(format!(
        "target/fixtures/cli-cache/shared-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
    let (code, stderr) = check_cached(&fixtures().path("counting"), &dir, &[]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stderr.contains("refusing the code cache")
            && stderr.contains("mode 0777: others can write to it")
            && stderr.contains("compiling without the cache"),
        "{stderr}"
    );
    assert_eq!(entries(&dir), 0, "nothing written there");
}
