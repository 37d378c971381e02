//! `hymes serve` against software nobody here wrote:
//! - PyPI's `openpi-client==0.1.2` (python/openpi-clients/tests, pytest): metadata, LIBERO's and
//!   RoboMemArena's observations, every malformed frame, 64 concurrent sessions, the api key,
//!   /healthz. Needs `HYMES_OPENPI_PYTHON` (the venv `scripts/setup-openpi-client` makes; the
//!   test command sets it); without it each test says it skipped and why.
//! - openpi's unmodified LIBERO client (`main.py`, run by `scripts/libero-client`) driving real
//!   LIBERO (robosuite + MuJoCo) against the server, asserted on the server side: every request
//!   had LIBERO's schema, and the end effector rose toward the program's target while it
//!   steered. Needs `HYMES_LIBERO=1` (set by the test command once `scripts/setup-libero` made
//!   its venv).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use hymes_loop::record::Identity;
use hymes_policy::PolicySource;
use hymes_runtime::{Limits, Sandbox};
use hymes_serve::{ServeConfig, ServeEvent, ServedProgram, Server};

fn root() -> PathBuf {
    hymes_tests::workspace_root()
}

fn start(configure: impl FnOnce(&mut ServeConfig)) -> (Server, mpsc::Receiver<ServeEvent>) {
    let program = Sandbox::new(Limits::default())
        .expect("sandbox")
        .load(&hymes_tests::fixtures().bytes("lift"))
        .expect("the lift program loads");
    let identity = |name: &str| Identity {
        name: name.into(),
        digest: "0".repeat(64),
    };
    let mut config = ServeConfig::new(
        PolicySource::Folder(Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/libero-hold")),
        identity("libero-hold"),
        Some(ServedProgram {
            program,
            identity: identity("lift.wasm"),
        }),
    );
    config.addr = "127.0.0.1:0".parse().expect("addr");
    let (tx, rx) = mpsc::channel();
    config.events = Some(tx);
    configure(&mut config);
    (Server::start(config).expect("the server starts"), rx)
}

/// The openpi-client venv's python, or None (the reason printed) when the test command did not
/// make it.
fn openpi_python() -> Option<PathBuf> {
    match std::env::var_os("HYMES_OPENPI_PYTHON") {
        Some(p) => Some(PathBuf::from(p)),
        None => {
            eprintln!(
                "skipped: HYMES_OPENPI_PYTHON is not set (scripts/test sets it after scripts/setup-openpi-client)"
            );
            None
        }
    }
}

/// Runs the pytest suite against `server`, printing its output; the test fails when pytest does.
fn pytest(python: &Path, server: &Server, extra: &[&str]) {
    let url = format!("ws://{}", server.addr());
    let started = Instant::now();
    let output = Command::new(python)
        .current_dir(root().join("python/openpi-clients"))
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "tests",
            "--server",
        ])
        .arg(&url)
        .args(extra)
        .output()
        .expect("runs pytest");
    let text = String::from_utf8_lossy(&output.stdout);
    eprintln!("{text}{}", String::from_utf8_lossy(&output.stderr));
    let summary = text
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("");
    eprintln!(
        "openpi-client suite {extra:?}: {summary} ({:.1} s)",
        started.elapsed().as_secs_f64()
    );
    assert!(
        output.status.success(),
        "openpi-client's suite failed against hymes serve: {summary}"
    );
    assert!(
        summary.contains("passed"),
        "the suite ran no test: {summary}"
    );
}

#[test]
fn openpi_client_suite_against_hymes_serve() {
    let Some(python) = openpi_python() else {
        return;
    };
    let (server, events) = start(|c| c.max_sessions = 64);
    pytest(&python, &server, &["--max-sessions", "64"]);
    // The server side saw the real client's requests.
    assert!(
        events.try_iter().count() > 64,
        "fewer requests than sessions"
    );
}

/// The bounds the suite checks when it is told them: a small session bound, an episode budget,
/// a short idle timeout.
#[test]
fn openpi_client_suite_against_the_servers_bounds() {
    let Some(python) = openpi_python() else {
        return;
    };
    let (server, _events) = start(|c| {
        c.max_sessions = 8;
        c.episode_requests = Some(3);
        c.idle_timeout = Duration::from_secs(2);
    });
    pytest(
        &python,
        &server,
        &[
            "--max-sessions",
            "8",
            "--episode-requests",
            "3",
            "--idle-timeout-s",
            "2",
        ],
    );
}

#[test]
fn openpi_client_suite_with_an_api_key() {
    let Some(python) = openpi_python() else {
        return;
    };
    let (server, _events) = start(|c| c.api_key = Some("hymes-test-key".into()));
    pytest(
        &python,
        &server,
        &["--api-key", "hymes-test-key", "-k", "api_key"],
    );
}

/// The keys, dtypes and shapes openpi's LIBERO client sends (../shared/facts/libero.md).
const LIBERO_SCHEMA: [(&str, &str); 4] = [
    ("observation/image", "|u1 [224, 224, 3]"),
    ("observation/wrist_image", "|u1 [224, 224, 3]"),
    ("observation/state", "<f8 [8]"),
    ("prompt", "str"),
];

/// One served request of a LIBERO episode, as the server saw it.
#[derive(Debug)]
#[allow(dead_code)] // `request` and `stage` are read by the failure messages' Debug.
struct Served {
    request: u32,
    ee: [f64; 3],
    steered: bool,
    stage: u32,
}

/// Requests per LIBERO episode before the server ends it (six chunks of five rows: 30 control
/// steps after main.py's 10 no-op steps).
const EPISODE_REQUESTS: u32 = 6;

#[test]
fn openpi_libero_client_drives_real_libero_steered_by_the_program() {
    if std::env::var("HYMES_LIBERO").as_deref() != Ok("1") {
        eprintln!(
            "skipped: HYMES_LIBERO is not 1 (scripts/test sets it after scripts/setup-libero)"
        );
        return;
    }
    let (server, events) = start(|c| c.episode_requests = Some(EPISODE_REQUESTS));
    let started = Instant::now();
    let mut child = Command::new(root().join("scripts/libero-client"))
        .args([
            "--args.host",
            "127.0.0.1",
            "--args.port",
            &server.addr().port().to_string(),
            "--args.num-trials-per-task",
            "1",
            "--args.task-suite-name",
            "libero_spatial",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("runs scripts/libero-client");
    // main.py logs to stderr; keep its lines for the failure message.
    let stderr = child.stderr.take().expect("stderr");
    let log = std::thread::spawn(move || {
        BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
            .collect::<Vec<String>>()
    });
    let deadline = Instant::now() + Duration::from_secs(20 * 60);
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("the LIBERO client ran over 20 minutes");
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let lines = log.join().unwrap_or_default();
    let tail = lines[lines.len().saturating_sub(30)..].join("\n");
    assert!(status.success(), "main.py failed ({status}):\n{tail}");
    let seen: Vec<ServeEvent> = events.try_iter().collect();
    eprintln!(
        "LIBERO: main.py ran in {:.0} s, {} requests served",
        started.elapsed().as_secs_f64(),
        seen.len()
    );
    // Every request had LIBERO's schema.
    for ServeEvent::Request {
        schema,
        session,
        request,
        ..
    } in &seen
    {
        let keys: Vec<(&str, &str)> = schema
            .iter()
            .map(|(k, v)| (k.as_str(), v.as_str()))
            .collect();
        assert_eq!(
            keys, LIBERO_SCHEMA,
            "session {session} request {request} had another schema"
        );
    }
    // One episode per libero_spatial task (ten), each served EPISODE_REQUESTS requests.
    let mut episodes: std::collections::BTreeMap<(u64, u32), Vec<Served>> = Default::default();
    for ServeEvent::Request {
        session,
        episode,
        request,
        ee_position,
        steered,
        stage,
        ..
    } in &seen
    {
        episodes
            .entry((*session, *episode))
            .or_default()
            .push(Served {
                request: *request,
                ee: *ee_position,
                steered: *steered,
                stage: *stage,
            });
    }
    assert_eq!(
        episodes.len(),
        10,
        "one episode per libero_spatial task:\n{tail}"
    );
    let mut risen = Vec::new();
    for ((session, episode), requests) in &episodes {
        assert_eq!(
            requests.len(),
            EPISODE_REQUESTS as usize,
            "session {session} episode {episode}: requests {requests:?}"
        );
        assert!(
            requests[0].steered,
            "the program steered the episode's first chunk"
        );
        let start = requests[0].ee[2];
        let last = requests.last().map_or(start, |r| r.ee[2]);
        risen.push(last - start);
    }
    eprintln!(
        "LIBERO: end-effector rise per episode over {EPISODE_REQUESTS} requests (m): {risen:.3?}"
    );
    // The program targets 10 cm above the start; LIBERO's controller moved 5.3 cm in 5 steps of
    // full action (libero.md), and the state that comes back lags the last chunk by its rows.
    for (i, rise) in risen.iter().enumerate() {
        assert!(
            *rise > 0.04,
            "episode {i}: the end effector rose {rise:.3} m toward the program's +0.10 m target"
        );
    }
}
