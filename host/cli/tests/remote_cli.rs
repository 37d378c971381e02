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

/// A `hymes serve` child process, killed when dropped.
struct Serving(std::process::Child);

impl Drop for Serving {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `hymes serve ARGS --port 0` and reads the address from its first line.
fn serve(args: &[&str]) -> (Serving, String) {
    use std::io::BufRead;
    let mut child = Command::new(env!("CARGO_BIN_EXE_hymes"))
        .arg("serve")
        .args(args)
        .args(["--port", "0", "--policies", "1"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("runs hymes serve");
    let stdout = child.stdout.take().expect("stdout");
    let mut line = String::new();
    std::io::BufReader::new(stdout)
        .read_line(&mut line)
        .expect("the first line");
    let serving = Serving(child);
    let url = line
        .trim()
        .strip_prefix("hymes serve: listening on ")
        .unwrap_or_else(|| panic!("the first line names the address: {line:?}"))
        .to_string();
    (serving, url)
}

/// One LIBERO-shaped request to `url`: the metadata and the reply's `hymes` map.
fn one_request(url: &str) -> (rmpv::Value, rmpv::Value) {
    use hymes_remote::codec::{self, Array};
    use tokio_tungstenite::tungstenite::{self, Message};
    let stream = std::net::TcpStream::connect(url.trim_start_matches("ws://")).expect("tcp");
    stream
        .set_read_timeout(Some(std::time::Duration::from_secs(30)))
        .expect("timeout");
    let (mut ws, _) = tungstenite::client(format!("{url}/"), stream).expect("handshake");
    let metadata = match ws.read().expect("metadata") {
        Message::Binary(b) => codec::from_bytes(&b).expect("a map"),
        other => panic!("{other:?}"),
    };
    let state: Vec<u8> = [-0.05f64, 0.02, 1.17, 3.1, 0.0, 0.1, 0.039, -0.039]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let request = codec::message(vec![
        (
            "observation/state",
            Array {
                dtype: codec::Dtype::F64,
                shape: vec![8],
                data: state,
            }
            .to_value(),
        ),
        ("prompt", rmpv::Value::from("lift the bowl")),
    ]);
    ws.send(Message::binary(codec::to_bytes(&request)))
        .expect("send");
    let reply = match ws.read().expect("a reply") {
        Message::Binary(b) => codec::from_bytes(&b).expect("a map"),
        other => panic!("expected a reply, got {other:?}"),
    };
    let hymes = codec::get(&reply, "hymes").expect("hymes").clone();
    (metadata, hymes)
}

#[test]
fn hymes_serve_steers_a_velocity_server_and_serves_it_unsteered_with_baseline() {
    let toy = ToyServer::start(ToyConfig::libero()).expect("toy server");
    let lift = hymes_tests::fixtures().path("lift");
    let lift = lift.to_str().expect("utf-8 path");
    let (_serving, url) = serve(&["--policy", &toy.url, "--program", lift]);
    let (metadata, hymes) = one_request(&url);
    assert_eq!(
        hymes_remote::codec::get_str(&metadata, "action_space"),
        Ok("ee-delta")
    );
    assert_eq!(hymes_remote::codec::get_str(&metadata, "mode"), Ok("hymes"));
    let lambda = hymes_remote::codec::get(&hymes, "lambda").and_then(rmpv::Value::as_f64);
    assert!(
        lambda.is_some_and(|l| l > 0.0),
        "steered: lambda {lambda:?}"
    );
    assert_eq!(
        toy.stats().velocities,
        10,
        "one velocity call per Euler step"
    );

    let (_baseline, url) = serve(&["--policy", &toy.url, "--baseline"]);
    let (metadata, hymes) = one_request(&url);
    assert_eq!(
        hymes_remote::codec::get_str(&metadata, "mode"),
        Ok("baseline")
    );
    assert_eq!(
        hymes_remote::codec::get(&hymes, "lambda"),
        Some(&rmpv::Value::Nil),
        "nothing steers the baseline"
    );
}

#[test]
fn hymes_serve_arguments_and_an_unreachable_server_are_clear_errors() {
    let lift = hymes_tests::fixtures().path("lift");
    let lift = lift.to_str().expect("utf-8 path");
    for (args, says) in [
        (
            vec![
                "serve",
                "--policy",
                "ws://127.0.0.1:9",
                "--baseline",
                "--program",
                lift,
            ],
            "cannot be used with",
        ),
        (
            vec!["serve", "--policy", "ws://127.0.0.1:9"],
            "--program <PROGRAM>",
        ),
        (
            vec![
                "serve",
                "--policy",
                "ws://127.0.0.1:9",
                "--baseline",
                "--port",
                "0",
            ],
            "cannot open the policy ws://127.0.0.1:9: cannot connect",
        ),
        (
            vec![
                "serve",
                "--policy",
                "ws://127.0.0.1:9",
                "--baseline",
                "--host",
                "0.0.0.0",
                "--port",
                "0",
            ],
            "--host 0.0.0.0 is not loopback and no --api-key-env is set",
        ),
        (
            vec![
                "serve",
                "--policy",
                "ws://127.0.0.1:9",
                "--baseline",
                "--first-request-timeout-s",
                "0",
            ],
            "--first-request-timeout-s 0 is not a positive number of seconds",
        ),
        (
            vec![
                "serve",
                "--policy",
                "ws://127.0.0.1:9",
                "--baseline",
                "--max-sessions-per-peer",
                "0",
            ],
            "--max-sessions-per-peer must be at least 1",
        ),
        (
            vec![
                "serve",
                "--policy",
                "ws://127.0.0.1:9",
                "--baseline",
                "--max-prompt-bytes",
                "0",
            ],
            "--max-prompt-bytes must be at least 1",
        ),
        (
            vec![
                "serve",
                "--policy",
                "ws://127.0.0.1:9",
                "--baseline",
                "--keypoint-noise",
                "2",
            ],
            "--keypoint-noise 2 is not a noise level in metres",
        ),
    ] {
        let out = hymes(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} must fail");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
}
