//! `hymes learn` end to end, on the seeded-bug draft (`tests/learn/draft`: the counting program
//! with its rest radius at 0.20 m, so the button task's plan ends with the arm still by the
//! button) on the button task, with the arena's scripted expert moving the arm (the program is
//! what is learned, not the policy), on development seeds:
//!
//! - the scripted agent (`tests/learn/agent.sh`) fixes the bug, then makes it worse, then makes
//!   select loop forever, then hangs: learn keeps the fix, with lineage, and rejects the others,
//!   each with its reason; a rerun on the same folder goes on after the last finished round, a
//!   round a crash cut short is done again, and other settings on that folder are refused;
//! - an edit that does not compile is rejected, and the next round's DIGEST.md shows the agent
//!   the compiler's error;
//! - the built-in chat agent against a stub OpenAI-compatible server (a std TcpListener thread)
//!   that answers with the fix as a unified diff: kept, and the API key is sent but never
//!   written anywhere.
//!
//! The runs share one cargo target folder, so the SDK compiles for wasm32-wasip2 once, and take
//! turns with it ([`TARGET`]): cargo fingerprints a standalone crate by its path relative to its
//! own workspace, so two learn workspaces of the same draft are one crate to it, and a build of
//! one while another's edit is older than the last build would be taken as fresh.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .expect("the repository")
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn target_dir() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("learn-target")
}

/// Held by each test for its runs of `hymes learn` on [`target_dir`].
static TARGET: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn take_the_target() -> std::sync::MutexGuard<'static, ()> {
    // A test that failed while holding it leaves it poisoned; the folder is still usable.
    TARGET
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn learn(out: &Path, agent: &str, rounds: u32, env: &[(&str, &str)]) -> Output {
    let output = Command::new(env!("CARGO_BIN_EXE_hymes"))
        .current_dir(repo())
        .args([
            "learn",
            "--program",
            "tests/learn/draft",
            "--task",
            "real-button-count",
        ])
        .args(["--expert", "--episodes", "3", "--seed", "10000"])
        .args(["--eval-episodes", "2", "--eval-seed", "0"])
        .args(["--agent", agent, "--rounds", &rounds.to_string()])
        .args(["--agent-timeout", "5", "--workers", "1"])
        .arg("--out")
        .arg(out)
        .arg("--target-dir")
        .arg(target_dir())
        .envs(env.iter().copied())
        .output()
        .expect("run hymes");
    assert!(
        output.status.success(),
        "hymes learn failed ({}):\n{}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

fn json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn state_after(out: &Path) -> Value {
    json(&out.join("state.json"))
}

fn inspect(artifact: &Path) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_hymes"))
        .args(["inspect", "--json"])
        .arg(artifact)
        .output()
        .expect("run hymes inspect");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    serde_json::from_slice(&out.stdout).expect("inspect's JSON")
}

#[test]
fn learn_keeps_the_fix_and_rejects_worse_hostile_and_hanging_candidates() {
    let _target = take_the_target();
    let out = scratch("learn-scripted");
    let agent = format!(
        "sh {} fix,worse,hostile,hang",
        repo().join("tests/learn/agent.sh").display()
    );
    learn(&out, &agent, 2, &[]);
    let state = json(&out.join("state.json"));
    assert_eq!(state["rounds"].as_array().map(Vec::len), Some(2));
    // The rerun goes on after round 2.
    let again = learn(&out, &agent, 4, &[]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(stderr.contains("2 round(s) finished"), "{stderr}");
    assert!(
        !stderr.contains("round 1/4"),
        "round 1 ran again:\n{stderr}"
    );

    let report = json(&out.join("report.json"));
    let rounds = report["rounds"].as_array().expect("rounds");
    assert_eq!(rounds.len(), 4, "{report:#}");
    let reason = |i: usize| rounds[i]["reason"].as_str().unwrap_or_default().to_string();
    let tsr = |v: &Value| v["tsr"].as_f64().expect("a TSR");
    let initial = tsr(&report["initial"]);
    let fixed = tsr(&rounds[0]["candidate"]);
    assert!(
        initial < 0.5,
        "the seeded bug should fail most episodes: {initial}"
    );
    assert!(fixed >= initial + 0.05, "the fix: {initial} -> {fixed}");
    assert_eq!(rounds[0]["kept"], true, "{}", reason(0));
    assert!(reason(0).contains("every check passes"), "{}", reason(0));
    // hymes-eval's `reference` check, the current program the reference, the margin its gain.
    assert_eq!(rounds[1]["kept"], false);
    assert!(
        reason(1).contains("reference: TSR")
            && reason(1).contains("is not at least the reference's")
            && reason(1).contains("+ min gain 0.050"),
        "{}",
        reason(1)
    );
    assert_eq!(rounds[2]["kept"], false);
    assert!(reason(2).contains("limits"), "{}", reason(2));
    assert_eq!(rounds[3]["kept"], false);
    assert!(reason(3).contains("time bound"), "{}", reason(3));
    assert_eq!(rounds[3]["agent"]["kind"], "timed-out");
    assert!(rounds[3]["candidate"].is_null());
    assert_eq!(tsr(&report["last"]), fixed);
    assert_eq!(report["last_artifact"], "round-001/artifact.wasm");
    assert_eq!(
        report["development_seeds"],
        serde_json::json!([10000, 10002])
    );
    assert_eq!(report["heldout"]["seeds"], serde_json::json!([0, 1]));

    // The kept artifact's lineage: the parent (round 0's artifact), the round, traces, scores.
    let kept = inspect(&out.join("round-001/artifact.wasm"));
    let manifest = &kept["manifest"];
    assert_eq!(manifest["parent"], state["initial"]["digest"], "{kept:#}");
    assert_eq!(manifest["tasks"], serde_json::json!(["real-button-count"]));
    let lineage = manifest["lineage"].as_array().expect("lineage");
    assert_eq!(lineage.len(), 1, "{kept:#}");
    assert_eq!(lineage[0]["editor"], "agent:sh");
    assert_eq!(lineage[0]["scores"]["round"], 1.0);
    assert_eq!(lineage[0]["scores"]["tsr"], fixed);
    assert_eq!(lineage[0]["scores"]["parent-tsr"], initial);
    assert_eq!(
        lineage[0]["traces"],
        serde_json::json!(["round-000/rollouts.mcap", "round-001/rollouts.mcap"])
    );
    assert!(out.join("round-000/rollouts.mcap").is_file());
    assert_eq!(
        std::fs::read(out.join("program.wasm")).ok(),
        std::fs::read(out.join("round-001/artifact.wasm")).ok()
    );
    let svg = std::fs::read_to_string(out.join("tsr.svg")).expect("tsr.svg");
    assert!(svg.contains("<svg") && svg.contains("TSR by round"));
    // A crash during round 4: the state holds three rounds and round 4's folder is half
    // written. The rerun does round 4 again from a clean folder.
    let mut cut = state_after(&out);
    cut["rounds"].as_array_mut().expect("rounds").pop();
    std::fs::write(out.join("state.json"), cut.to_string()).expect("write the state");
    std::fs::write(out.join("round-004/half-written"), "x").expect("write");
    let again = learn(&out, &agent, 4, &[]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(stderr.contains("3 round(s) finished"), "{stderr}");
    assert!(!out.join("round-004/half-written").exists());
    assert_eq!(
        state_after(&out)["rounds"].as_array().map(Vec::len),
        Some(4)
    );
    // Other settings on the same folder are refused, naming the one that differs.
    let other = Command::new(env!("CARGO_BIN_EXE_hymes"))
        .current_dir(repo())
        .args([
            "learn",
            "--program",
            "tests/learn/draft",
            "--task",
            "real-button-count",
        ])
        .args([
            "--expert",
            "--episodes",
            "3",
            "--seed",
            "10001",
            "--rounds",
            "4",
        ])
        .args(["--agent", &agent])
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run hymes");
    assert_eq!(other.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&other.stderr);
    assert!(
        stderr.contains("state.json") && stderr.contains("seed differs"),
        "{stderr}"
    );

    // The agent's workspace had the digest of the failing episodes.
    let digest =
        std::fs::read_to_string(out.join("round-001/workspace/DIGEST.md")).expect("digest");
    assert!(
        digest.contains("plan done") && digest.contains("PACE"),
        "{digest}"
    );
}

#[test]
fn a_candidate_that_does_not_build_is_rejected_and_the_next_digest_shows_the_compiler_error() {
    let _target = take_the_target();
    let out = scratch("learn-broken");
    let agent = format!(
        "sh {} break,nothing",
        repo().join("tests/learn/agent.sh").display()
    );
    learn(&out, &agent, 2, &[]);
    let report = json(&out.join("report.json"));
    let round = &report["rounds"][0];
    assert_eq!(round["kept"], false, "{report:#}");
    let reason = round["reason"].as_str().unwrap_or_default();
    assert!(
        reason.starts_with("the candidate does not build: cargo could not build"),
        "{reason}"
    );
    assert!(round["candidate"].is_null());
    // The agent of round 2 reads why: rustc's error, naming the undefined value.
    let digest =
        std::fs::read_to_string(out.join("round-002/workspace/DIGEST.md")).expect("digest");
    assert!(
        digest.contains("the last candidate was rejected: the candidate does not build"),
        "{digest}"
    );
    assert!(
        digest.contains("## The last candidate's build errors")
            && digest.contains("error[E0425]: cannot find value `not_a_radius_m` in this scope"),
        "{digest}"
    );
    let log = state_after(&out)["rounds"][0]["build_log"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(log.lines().count() <= 60 && log.len() <= 4096, "{log}");
    assert_eq!(report["rounds"][1]["reason"], "the agent changed nothing");
}

/// A stub chat server: answers every request with `reply` as the message content and hands each
/// request (head and body) back.
fn stub_server(reply: String) -> (String, std::sync::mpsc::Receiver<String>) {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind");
    let url = format!("http://{}/v1", listener.local_addr().expect("addr"));
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        // Bounded: the test makes one request; a few more at most.
        for stream in listener.incoming().take(4) {
            let Ok(mut stream) = stream else { break };
            let mut reader = BufReader::new(stream.try_clone().expect("clone"));
            let mut head = String::new();
            let mut length = 0usize;
            loop {
                let mut line = String::new();
                if reader.read_line(&mut line).unwrap_or(0) == 0 || line == "\r\n" {
                    break;
                }
                if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
                    length = v.trim().parse().unwrap_or(0);
                }
                head.push_str(&line);
            }
            let mut body = vec![0; length];
            let _ = reader.read_exact(&mut body);
            let answer = serde_json::json!({
                "choices": [{"message": {"role": "assistant", "content": reply}}]
            })
            .to_string();
            let _ = write!(
                stream,
                "HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{answer}",
                answer.len()
            );
            let _ = tx.send(format!("{head}\n{}", String::from_utf8_lossy(&body)));
        }
    });
    (url, rx)
}

fn files_under(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let path = entry.path();
        if path.is_dir() {
            files_under(&path, out);
        } else {
            out.push(path);
        }
    }
}

#[test]
fn the_chat_agent_applies_a_servers_diff_and_never_writes_the_key() {
    let _target = take_the_target();
    let out = scratch("learn-chat");
    // The model miscounts the line (130, not 132): the hunk applies where it matches.
    let reply = "The arm is judged at rest too far away.\n\n```diff\n--- a/src/lib.rs\n+++ b/src/lib.rs\n@@ -130,1 +130,1 @@\n-const REST_RADIUS_M: f64 = 0.20;\n+const REST_RADIUS_M: f64 = 0.02;\n```\n";
    let (url, requests) = stub_server(reply.into());
    let secret = "sk-test-not-a-real-key-4711";
    learn(
        &out,
        &format!("openai:{url}"),
        1,
        &[
            ("HYMES_LEARN_API_KEY", secret),
            ("HYMES_LEARN_MODEL", "stub-coder"),
        ],
    );
    let request = requests.try_recv().expect("the server was asked");
    assert!(
        request.contains(&format!("authorization: Bearer {secret}")),
        "{request}"
    );
    assert!(request.contains("stub-coder") && request.contains("Failure digest"));
    assert!(
        request.contains("REST_RADIUS_M"),
        "the request should carry the source"
    );
    let report = json(&out.join("report.json"));
    let round = &report["rounds"][0];
    assert_eq!(round["kept"], true, "{report:#}");
    assert_eq!(round["changed"], serde_json::json!(["src/lib.rs"]));
    let mut files = Vec::new();
    files_under(&out, &mut files);
    assert!(files.iter().any(|f| f.ends_with("agent.log")));
    for f in files {
        let bytes = std::fs::read(&f).unwrap_or_default();
        assert!(
            !String::from_utf8_lossy(&bytes).contains(secret),
            "{} holds the API key",
            f.display()
        );
    }
}
