//! RoboMemArena's own harness against `hymes serve`: its `eval_tasks2_26.py`, unmodified from the
//! outside folder, run by `scripts/robomemarena-eval` on the fork `scripts/setup-robomemarena`
//! lays over LIBERO, through python/robomemarena's adapter (PyPI's openpi-client) to a server
//! with the `libero-hold` ONNX policy and the `lift` program. Asserted: the harness's CSR/TSR
//! lines, read back and parsed, and on the server side that every request came with the
//! adapter's `hymes/keypoints` map and that the program saw the task's objects through the
//! tracker (the simulated detector's errors on). Also the adapter's unit tests (pytest: the ray-cast
//! visibility, the state it sends) and the smoke over the paper's 12 tasks. These need `HYMES_ROBOMEMARENA=1`
//! (scripts/test sets it once `scripts/setup-robomemarena` has laid the fork; `0` skips them, and
//! each says why it skipped). The bad-input tests need nothing.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use hymes_loop::record::Identity;
use hymes_runtime::{Limits, Sandbox};
use hymes_serve::{ServeConfig, ServeEvent, ServedProgram, Server};

fn root() -> PathBuf {
    hymes_tests::workspace_root()
}

fn enabled(test: &str) -> bool {
    match std::env::var("HYMES_ROBOMEMARENA").as_deref() {
        Ok("1") => true,
        Ok(other) => {
            eprintln!("skipped {test}: HYMES_ROBOMEMARENA is {other:?}, not 1");
            false
        }
        Err(_) => {
            eprintln!(
                "skipped {test}: HYMES_ROBOMEMARENA is not set (scripts/test sets it after scripts/setup-robomemarena)"
            );
            false
        }
    }
}

/// Runs `command` to its end or `limit`, returning what it printed.
fn run(mut command: Command, limit: Duration) -> Output {
    let mut child = command
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the command starts");
    let mut out = child.stdout.take().expect("stdout");
    let mut err = child.stderr.take().expect("stderr");
    let out = std::thread::spawn(move || {
        let mut s = Vec::new();
        let _ = out.read_to_end(&mut s);
        s
    });
    let err = std::thread::spawn(move || {
        let mut s = Vec::new();
        let _ = err.read_to_end(&mut s);
        s
    });
    let status = hymes_tests::wait_within(&mut child, limit, &format!("{command:?}"));
    Output {
        status,
        stdout: out.join().unwrap_or_default(),
        stderr: err.join().unwrap_or_default(),
    }
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// The number after `prefix` up to `end` in the first line holding `prefix`.
fn number_after(log: &str, prefix: &str, end: char) -> Option<f64> {
    let line = log.lines().find(|l| l.contains(prefix))?;
    let rest = &line[line.find(prefix)? + prefix.len()..];
    rest[..rest.find(end)?].trim().parse().ok()
}

fn start_server() -> (Server, mpsc::Receiver<ServeEvent>) {
    let program = Sandbox::new(Limits::default())
        .expect("sandbox")
        .load(&hymes_tests::fixtures().bytes("lift"))
        .expect("the lift program loads");
    let identity = |name: &str| Identity {
        name: name.into(),
        digest: "0".repeat(64),
    };
    let mut config = ServeConfig::new(
        hymes_policy::PolicySource::Folder(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/libero-hold"),
        ),
        identity("libero-hold"),
        Some(ServedProgram {
            program,
            identity: identity("lift.wasm"),
        }),
    );
    config.addr = "127.0.0.1:0".parse().expect("addr");
    // The simulated detector's errors (bias, correlated noise, misses, false sightings) are the
    // tracker's, on the server side: the adapter reports the simulator's positions as they are.
    config.detector = hymes_env::PerceptionConfig::default();
    let (tx, rx) = mpsc::channel();
    config.events = Some(tx);
    (Server::start(config).expect("the server starts"), rx)
}

/// One request as the adapter logged it (python/robomemarena/hymes_adapter.py's `log`).
#[derive(Debug)]
struct Sent {
    visible: BTreeMap<String, bool>,
    position: BTreeMap<String, [f64; 3]>,
}

fn parse_log(path: &Path) -> Vec<Sent> {
    let raw = std::fs::read_to_string(path).expect("the adapter wrote its log");
    raw.lines()
        .map(|line| {
            let v: serde_json::Value = serde_json::from_str(line).expect("a JSON line");
            let visible = v["visible"]
                .as_object()
                .expect("visible")
                .iter()
                .map(|(k, b)| (k.clone(), b.as_bool().expect("a bool")))
                .collect();
            let position = v["position"]
                .as_object()
                .expect("position")
                .iter()
                .map(|(k, p)| {
                    let p: Vec<f64> = p
                        .as_array()
                        .expect("an array")
                        .iter()
                        .map(|x| x.as_f64().expect("a number"))
                        .collect();
                    (k.clone(), [p[0], p[1], p[2]])
                })
                .collect();
            Sent { visible, position }
        })
        .collect()
}

const TASK: &str = "6";
const MAX_STEPS: usize = 40;
const REPLAN_STEPS: usize = 5;

#[test]
fn robomemarenas_harness_scores_a_task_through_the_adapter_and_hymes_serve() {
    if !enabled("RoboMemArena's harness against hymes serve") {
        return;
    }
    let (server, events) = start_server();
    let work = tempfile::tempdir().expect("tempdir");
    let log = work.path().join("requests.jsonl");
    let started = Instant::now();
    let mut command = Command::new(root().join("scripts/robomemarena-eval"));
    command
        .arg("--server")
        .arg(format!("ws://{}", server.addr()))
        .arg("--log")
        .arg(&log)
        .args(["--task-id", TASK, "--num-trials-per-task", "1"])
        .args(["--max-steps", &MAX_STEPS.to_string()])
        .args(["--replan-steps", &REPLAN_STEPS.to_string()]);
    let output = run(command, Duration::from_secs(10 * 60));
    let (stdout, stderr) = (text(&output.stdout), text(&output.stderr));
    let tail: String = stderr
        .lines()
        .rev()
        .take(40)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect::<Vec<_>>()
        .join("\n");
    assert!(
        output.status.success(),
        "scripts/robomemarena-eval failed ({}):\n{stdout}\n{tail}",
        output.status
    );
    eprintln!(
        "RoboMemArena task {TASK}: the harness ran in {:.0} s",
        started.elapsed().as_secs_f64()
    );

    // The harness's own lines (its logging, on stderr), read back and parsed.
    let csr = number_after(&stderr, "Final result - average stage success rate = ", '%')
        .unwrap_or_else(|| panic!("no CSR line from the harness:\n{tail}"));
    let tsr = number_after(&stderr, "Final result - BDDL goal success rate: ", '/')
        .unwrap_or_else(|| panic!("no TSR line from the harness:\n{tail}"));
    assert!((0.0..=100.0).contains(&csr), "CSR {csr}");
    assert!(
        stderr.contains("Final result - BDDL goal success rate: ") && stderr.contains("/1 ("),
        "one trial scored:\n{tail}"
    );
    assert!(
        !stderr.contains("Episode failed"),
        "an episode raised:\n{tail}"
    );
    // The wrapper's result line says the same and the protocol.
    let result = stdout
        .lines()
        .rev()
        .find(|l| l.starts_with("robomemarena: task "))
        .unwrap_or_else(|| panic!("no result line:\n{stdout}"));
    eprintln!("{result}");
    assert!(
        result.contains(&format!("CSR {csr:.1} %")) && result.contains(&format!("({tsr:.0}/1)")),
        "the result line disagrees with the harness's CSR {csr} / TSR {tsr}/1: {result}"
    );
    assert!(
        result.contains("no camera observations") && result.contains("no videos"),
        "the protocol is said: {result}"
    );

    // Server side: one request per REPLAN_STEPS executed actions, each with keypoints.
    let seen: Vec<ServeEvent> = events.try_iter().collect();
    assert_eq!(
        seen.len(),
        MAX_STEPS / REPLAN_STEPS,
        "requests served for {MAX_STEPS} steps"
    );
    let sent = parse_log(&log);
    assert_eq!(sent.len(), seen.len(), "the adapter logged every request");
    let objects = ["bowl_drainer_1", "cookies_1", "tomato_sauce_1"];
    for (
        i,
        (
            ServeEvent::Request {
                schema,
                keypoints,
                prompt,
                episode,
                ..
            },
            sent,
        ),
    ) in seen.iter().zip(&sent).enumerate()
    {
        let schema: BTreeMap<&str, &str> = schema
            .iter()
            .map(|(k, v)| (k.as_str(), v.as_str()))
            .collect();
        assert_eq!(
            schema.get("observation/state"),
            Some(&"<f8 [8]"),
            "request {i}"
        );
        assert_eq!(
            schema.get("hymes/keypoints"),
            Some(&"map"),
            "request {i} came with the adapter's keypoint map: {schema:?}"
        );
        assert_eq!(schema.contains_key("hymes/reset"), i == 0, "request {i}");
        assert_eq!(prompt, "pour tomato sauce into bowl drainer");
        assert_eq!(*episode, 1);
        // The adapter reported the task's objects, each with a position on the table.
        for name in objects {
            assert!(
                sent.visible.contains_key(name),
                "request {i}: {name} not reported"
            );
        }
        // The program sees what was ever reported visible, through the tracker: nothing else,
        // near where the simulator had it (the detector's bias and noise are millimetres).
        for k in keypoints {
            assert!(
                sent.visible.contains_key(&k.name),
                "request {i}: the program saw {} that the adapter never reported",
                k.name
            );
            let p = sent.position[&k.name];
            let off = ((k.position.x - p[0]).powi(2)
                + (k.position.y - p[1]).powi(2)
                + (k.position.z - p[2]).powi(2))
            .sqrt();
            assert!(
                off < 0.05,
                "request {i}: {} seen {off:.3} m from where it was reported",
                k.name
            );
        }
        for name in objects {
            let ever_visible = sent.visible[name];
            if ever_visible {
                assert!(
                    keypoints.iter().any(|k| k.name == name),
                    "request {i}: {name} was reported in view, the program does not see it: {keypoints:?}"
                );
            }
        }
    }
    // The holding policy stays near its start: the objects were in the agentview camera's view.
    assert!(
        objects.iter().all(|name| sent[0].visible[*name]),
        "the first request saw every object: {:?}",
        sent[0].visible
    );
}

/// python/robomemarena/tests: visibility.py's ray casts on a small scene, the adapter's state
/// and its bad arguments.
#[test]
fn the_adapters_unit_tests() {
    if !enabled("the adapter's unit tests") {
        return;
    }
    let dir = text(
        &Command::new(root().join("scripts/setup-robomemarena"))
            .output()
            .expect("runs scripts/setup-robomemarena")
            .stdout,
    );
    let dir = PathBuf::from(dir.lines().last().expect("the folder").trim());
    let mut command = Command::new(dir.join("python"));
    command
        .current_dir(root().join("python/robomemarena"))
        .env("HYMES_ROBOMEMARENA_DIR", &dir)
        .args([
            "-m",
            "pytest",
            "-q",
            "-rs",
            "-p",
            "no:cacheprovider",
            "tests",
        ]);
    let output = run(command, Duration::from_secs(120));
    let out = text(&output.stdout);
    eprintln!("{out}{}", text(&output.stderr));
    assert!(output.status.success(), "pytest failed:\n{out}");
    assert!(out.contains(" passed"), "no test ran:\n{out}");
    assert!(!out.contains("skipped"), "a test module skipped:\n{out}");
}

/// The paper's 12 tasks (../shared/facts/robomemarena.md), as RoboMemArena numbers them.
const PAPER_TASKS: [u32; 12] = [18, 25, 26, 6, 8, 9, 2, 3, 20, 21, 23, 24];

#[test]
fn setup_robomemarenas_smoke_builds_and_steps_the_papers_twelve_tasks() {
    if !enabled("scripts/setup-robomemarena --smoke") {
        return;
    }
    let mut command = Command::new(root().join("scripts/setup-robomemarena"));
    command.args(["--smoke", "--steps", "10"]);
    let output = run(command, Duration::from_secs(10 * 60));
    let out = text(&output.stdout);
    eprintln!("{out}");
    assert!(
        output.status.success(),
        "the smoke failed:\n{out}\n{}",
        text(&output.stderr)
    );
    for task in PAPER_TASKS {
        let line = out
            .lines()
            .find(|l| l.starts_with(&format!("smoke: task {task} (")))
            .unwrap_or_else(|| panic!("no line for task {task}:\n{out}"));
        assert!(
            line.contains("built in") && line.contains("stepped 10"),
            "{line}"
        );
    }
    assert!(
        out.contains("without camera observations"),
        "the smoke says how it ran"
    );
}

#[test]
fn a_missing_outside_folder_is_named() {
    let missing = std::env::temp_dir().join("hymes-no-such-outside-folder");
    let output = Command::new(root().join("scripts/setup-robomemarena"))
        .env("HYMES_OUTSIDE", &missing)
        .output()
        .expect("runs scripts/setup-robomemarena");
    let err = text(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&missing.join("robomemarena").display().to_string())
            && err.contains("HYMES_OUTSIDE"),
        "{err}"
    );
}

#[test]
fn a_task_the_harness_does_not_have_is_named() {
    if !enabled("the wrapper's bad task ids") {
        return;
    }
    for (args, expect) in [
        (vec!["--task-id", "30"], "no RoboMemArena task 30"),
        (vec!["--task-id", "six"], "--task-id six"),
        (
            vec!["--task-id", "1"],
            "task 1 has its own eval_task1_only.py",
        ),
        (vec!["--max-steps", "3"], "give --task-id N"),
    ] {
        let output = Command::new(root().join("scripts/robomemarena-eval"))
            .args(&args)
            .output()
            .expect("runs scripts/robomemarena-eval");
        let err = text(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(expect), "{args:?}: {err}");
    }
}
