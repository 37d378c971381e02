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

/// Runs openpi's unmodified LIBERO `main.py` (one libero_spatial trial per task) against
/// `server`; its exit status and the last 30 lines of its log.
fn libero_client(server: &Server) -> (std::process::ExitStatus, String) {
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
    let status = hymes_tests::wait_within(
        &mut child,
        Duration::from_secs(20 * 60),
        "the LIBERO client",
    );
    let lines = log.join().unwrap_or_default();
    let tail = lines[lines.len().saturating_sub(30)..].join("\n");
    (status, tail)
}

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
    let (status, tail) = libero_client(&server);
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

/// `scripts/serve-vla ARGS --port 0`, killed when dropped.
/// Eq. 9's lambda0 for the random-weight VLA (`hymes serve --guidance 100,15,0.7`). The
/// default, 700, was tuned on the arena's ONNX policy; on tiny SmolVLA's random field it drives the
/// sample to saturation the other way (every z row at -1 of the envelope: the random network's
/// response to a perturbation that large is not the flow's contraction), while lambda0 100 lifts
/// the end effector 3 to 6 cm in six requests through the LIBERO stand-in where the unsteered
/// VLA sinks 11 to 14 cm (measured once here, 3 episodes each).
const VLA_LAMBDA0: f64 = 100.0;
/// How far the lift program lifts the end effector (plugins/lift's LIFT_M).
const LIFT_M: f64 = 0.10;

/// One main.py run against `hymes serve --policy <url>` (the lift program, or `--baseline`):
/// per episode, the end effector's rise over its requests, whether every chunk was steered with
/// lambda > 0, and its closest approach to the lift program's target height (the episode's first
/// height + 0.10 m), metres.
fn libero_through_vla(url: &str, steered: bool) -> Vec<(f64, bool, f64)> {
    let program = steered.then(|| ServedProgram {
        program: Sandbox::new(Limits::default())
            .expect("sandbox")
            .load(&hymes_tests::fixtures().bytes("lift"))
            .expect("the lift program loads"),
        identity: Identity {
            name: "lift.wasm".into(),
            digest: "0".repeat(64),
        },
    });
    let mut config = ServeConfig::new(
        PolicySource::parse(url),
        Identity {
            name: format!("remote {url}"),
            digest: "0".repeat(64),
        },
        program,
    );
    config.addr = "127.0.0.1:0".parse().expect("addr");
    config.episode_requests = Some(EPISODE_REQUESTS);
    config.served.schedule.lambda0 = VLA_LAMBDA0;
    let (tx, events) = mpsc::channel();
    config.events = Some(tx);
    let server = Server::start(config).expect("hymes serve --policy ws://... starts");
    let started = Instant::now();
    let (status, tail) = libero_client(&server);
    assert!(status.success(), "main.py failed ({status}):\n{tail}");
    // Per request: the end effector's height, lambda, served as the baseline, the plan done.
    type Seen = (f64, Option<f64>, bool, bool);
    let mut episodes: std::collections::BTreeMap<(u64, u32), Vec<Seen>> = Default::default();
    for ServeEvent::Request {
        session,
        episode,
        schema,
        ee_position,
        lambda,
        baseline,
        plan_done,
        ..
    } in events.try_iter()
    {
        let keys: Vec<(&str, &str)> = schema
            .iter()
            .map(|(k, v)| (k.as_str(), v.as_str()))
            .collect();
        assert_eq!(keys, LIBERO_SCHEMA, "LIBERO's schema");
        episodes.entry((session, episode)).or_default().push((
            ee_position[2],
            lambda,
            baseline,
            plan_done,
        ));
    }
    eprintln!(
        "LIBERO through SmolVLA ({}): main.py ran in {:.0} s, {} episodes",
        if steered { "steered" } else { "baseline" },
        started.elapsed().as_secs_f64(),
        episodes.len()
    );
    assert_eq!(
        episodes.len(),
        10,
        "one episode per libero_spatial task:\n{tail}"
    );
    episodes
        .values()
        .map(|requests| {
            assert_eq!(requests.len(), EPISODE_REQUESTS as usize, "{requests:?}");
            assert!(requests.iter().all(|r| r.2 != steered), "the mode");
            let rise = requests.last().map_or(0.0, |r| r.0) - requests[0].0;
            // Every chunk sampled while the program's stage was open was steered.
            let lambdas = requests
                .iter()
                .filter(|r| !r.3)
                .all(|r| r.1.is_some_and(|l| l > 0.0));
            let target = requests[0].0 + LIFT_M;
            let closest = requests
                .iter()
                .map(|r| (r.0 - target).abs())
                .fold(f64::INFINITY, f64::min);
            (rise, lambdas, closest)
        })
        .collect()
}

/// openpi's unmodified LIBERO client -> `hymes serve --policy ws://...` -> LeRobot's tiny
/// SmolVLA (random weights) behind python/hymes-vla in LIBERO's convention (`--libero`): the
/// lift program steers the VLA's field per Euler step (lambda > 0 on every request while its
/// plan is not done), and against the same VLA unsteered (`--baseline`) on the same ten tasks the
/// end effector rises more and comes closer to the program's target height. Measured here: mean
/// rise over six requests 0.216 m steered, 0.081 m unsteered (the random field, once steered,
/// keeps rising past the target: the lift stage holds only once PACE's 3-of-5 vote verified it).
/// Needs HYMES_LIBERO=1 and HYMES_VLA=1.
#[test]
fn openpi_libero_client_through_hymes_serve_steers_lerobots_smolvla() {
    if std::env::var("HYMES_LIBERO").as_deref() != Ok("1") {
        eprintln!(
            "skipped: HYMES_LIBERO is not 1 (scripts/test sets it after scripts/setup-libero)"
        );
        return;
    }
    if std::env::var("HYMES_VLA").as_deref() != Ok("1") {
        eprintln!("skipped: HYMES_VLA is not 1 (scripts/test sets it after scripts/setup-vla)");
        return;
    }
    let vla = hymes_tests::VlaServer::start(&["--model", "smolvla", "--tiny", "--libero"]);
    let url = vla.url.clone();
    // Both runs at once: each main.py is one thread, and the VLA's lock serialises its model.
    let baseline = {
        let url = url.clone();
        std::thread::spawn(move || libero_through_vla(&url, false))
    };
    let steered = libero_through_vla(&url, true);
    let baseline = baseline.join().expect("the baseline run");
    let mean = |runs: &[(f64, bool, f64)], f: fn(&(f64, bool, f64)) -> f64| {
        runs.iter().map(f).sum::<f64>() / runs.len() as f64
    };
    let (up, still) = (mean(&steered, |r| r.0), mean(&baseline, |r| r.0));
    let (near, far) = (mean(&steered, |r| r.2), mean(&baseline, |r| r.2));
    eprintln!(
        "LIBERO through SmolVLA: mean end-effector rise over {EPISODE_REQUESTS} requests: steered {up:.3} m, baseline {still:.3} m; closest approach to the target height: steered {near:.3} m, baseline {far:.3} m; per episode rise steered {:.3?}, baseline {:.3?}",
        steered.iter().map(|r| r.0).collect::<Vec<_>>(),
        baseline.iter().map(|r| r.0).collect::<Vec<_>>()
    );
    assert!(
        steered.iter().all(|r| r.1),
        "every steered request had lambda > 0: {steered:?}"
    );
    assert!(
        up > still + 0.03,
        "steered, the end effector rose {up:.3} m on average, unsteered {still:.3} m: the program's +0.10 m target"
    );
    assert!(
        near < far,
        "steered, the end effector came within {near:.3} m of the target height on average, unsteered within {far:.3} m"
    );
}
