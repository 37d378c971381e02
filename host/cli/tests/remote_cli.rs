//! `hymes run --policy` with a remote policy: a server's ws:// address or a `[remote]` folder
//! (hymes-remote's toy server stands in for a VLA), the bundled program steering, and the report
//! of what the server's calls cost; a folder that names no server is a clear error.

use std::path::PathBuf;
use std::process::{Command, Output};

use hymes_remote::toy::{ToyConfig, ToyServer};

fn hymes(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hymes"))
        .args(args)
        .output()
        .expect("runs")
}

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("remote_cli")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch folder");
    dir
}

#[test]
fn hymes_run_steers_a_remote_policy_and_reports_its_cost() {
    let server = ToyServer::start(ToyConfig::default()).expect("toy server");
    let out = hymes(&[
        "run",
        "--task",
        "transfer-butter-cheese-plate",
        "--episodes",
        "1",
        "--step-limit",
        "40",
        "--workers",
        "1",
        "--quiet",
        "--policy",
        &server.url,
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("hymes 1 episodes of transfer-butter-cheese-plate"),
        "{stdout}"
    );
    assert!(
        stdout.contains("policy server: 10 prefixes, 100 velocity calls"),
        "{stdout}"
    );
    assert!(stdout.contains("% of the model's time"), "{stdout}");
    let stats = server.stats();
    assert_eq!((stats.prefixes, stats.velocities), (10, 100));
    // `hymes run` is the paper's arm: the task instruction at every step.
    let instruction = hymes_arena::Task::by_id("transfer-butter-cheese-plate")
        .expect("registered")
        .instruction;
    assert!(
        stats.prompts.iter().all(|p| *p == instruction),
        "{:?}",
        stats.prompts
    );
}

#[test]
fn a_remote_folder_is_read_and_a_bad_one_is_a_clear_error() {
    let server = ToyServer::start(ToyConfig::default()).expect("toy server");
    let dir = scratch("good");
    std::fs::write(
        dir.join("policy.toml"),
        format!(
            "format = \"hymes-policy/1\"\nname = \"toy-remote\"\n[remote]\nurl = \"{}\"\n",
            server.url
        ),
    )
    .unwrap();
    let folder = dir.to_string_lossy().into_owned();
    let run = |policy: &str| {
        hymes(&[
            "run",
            "--task",
            "transfer-butter-cheese-plate",
            "--baseline",
            "--episodes",
            "1",
            "--step-limit",
            "8",
            "--workers",
            "1",
            "--quiet",
            "--policy",
            policy,
        ])
    };
    let out = run(&folder);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("policy server: 2 prefixes, 20 velocity calls"),
        "{stdout}"
    );

    let bad = scratch("bad");
    std::fs::write(
        bad.join("policy.toml"),
        "format = \"hymes-policy/1\"\nname = \"x\"\n[remote]\nurl = \"http://127.0.0.1:1\"\n",
    )
    .unwrap();
    let out = run(&bad.to_string_lossy());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("remote.url: \"http://127.0.0.1:1\" is not a ws:// address"),
        "{stderr}"
    );
}
