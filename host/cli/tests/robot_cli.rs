//! `hymes robot` end to end against six simulated STS3215 servos (feetech-cli's model on a pty,
//! python/feetech-bridge): scan, a guided calibration driven through stdin, status, and an
//! episode of real-button-count whose servos follow the policy's goals. Needs HYMES_FEETECH=1
//! (scripts/test sets it); skipped, saying so, without it.
#![allow(clippy::unwrap_used)]

#[path = "../../feetech/tests/support/bridge.rs"]
mod bridge;
mod support;

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::Duration;

use hymes_tests::fixtures;
use support::{hymes, scratch};

const IDS: [u8; 6] = [1, 2, 3, 4, 5, 6];

/// Mid-range at the servos' own 2048, as a simulated servo starts.
const FILE: &str = r#"{
    "shoulder_pan": {"id": 1, "drive_mode": 0, "homing_offset": 0, "range_min": 1000, "range_max": 3096},
    "shoulder_lift": {"id": 2, "drive_mode": 0, "homing_offset": 0, "range_min": 900, "range_max": 3196},
    "elbow_flex": {"id": 3, "drive_mode": 0, "homing_offset": 0, "range_min": 950, "range_max": 3146},
    "wrist_flex": {"id": 4, "drive_mode": 0, "homing_offset": 0, "range_min": 1000, "range_max": 3096},
    "wrist_roll": {"id": 5, "drive_mode": 0, "homing_offset": 0, "range_min": 0, "range_max": 4095},
    "gripper": {"id": 6, "drive_mode": 0, "homing_offset": 0, "range_min": 2000, "range_max": 3400}
}"#;

/// The ticks column of `hymes robot status`.
fn ticks(status: &str) -> Vec<i64> {
    status
        .lines()
        .filter(|l| {
            l.split_whitespace()
                .nth(1)
                .is_some_and(|id| id.parse::<u8>().is_ok())
        })
        .map(|l| l.split_whitespace().nth(2).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn scan_status_and_an_episode_of_real_button_count_on_six_simulated_servos() {
    let Some(bridge) = bridge::start("robot_run", &IDS) else {
        return;
    };
    let dir = scratch("robot", "run");
    let calibration = dir.join("arm.json");
    std::fs::write(&calibration, FILE).unwrap();
    let cal = calibration.to_str().unwrap();
    let port = bridge.pty.as_str();
    let timeout = ["--timeout-ms", "300"];

    let scan = hymes(&["robot", "scan", "--port", port, "--timeout-ms", "100"]);
    assert_eq!(scan.code, 0, "{}{}", scan.stdout, scan.stderr);
    for id in IDS {
        assert!(
            scan.stdout
                .contains(&format!("id {id}: model 777 (STS3215)")),
            "{}",
            scan.stdout
        );
    }
    assert!(
        scan.stdout.contains("6 servo(s) answered"),
        "{}",
        scan.stdout
    );

    // The servos do not hold the file's limits yet: refused, naming the register, until written.
    let refused = hymes(&["robot", "status", "--port", port, "--calibration", cal]);
    assert_eq!(refused.code, 2);
    assert!(
        refused.stderr.contains("Min_Position_Limit"),
        "{}",
        refused.stderr
    );
    let mut args = vec!["robot", "status", "--port", port, "--calibration", cal];
    args.extend(timeout);
    args.push("--write-calibration");
    let before = hymes(&args);
    assert_eq!(before.code, 0, "{}{}", before.stdout, before.stderr);
    assert_eq!(ticks(&before.stdout), [2048; 6], "{}", before.stdout);
    assert!(before.stdout.contains("end effector"), "{}", before.stdout);

    let report = dir.join("run.json");
    let program = fixtures().path("counting");
    let mut args = vec![
        "robot",
        "run",
        "--port",
        port,
        "--calibration",
        cal,
        "--task",
        "real-button-count",
        "--program",
        program.to_str().unwrap(),
        "--step-limit",
        "24",
        "--report",
        report.to_str().unwrap(),
        "--quiet",
    ];
    args.extend(timeout);
    let run = hymes(&args);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    assert!(run.stdout.contains("no ground truth"), "{}", run.stdout);
    assert!(run.stdout.contains("episode 0: ended by"), "{}", run.stdout);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["ground_truth"], false);
    assert_eq!(json["task"], "real-button-count");
    assert_eq!(json["mode"], "hymes");
    let episode = &json["episodes"][0];
    assert!(episode["rows"].as_u64().unwrap() > 0, "{episode}");
    assert!(json["safety"]["rows"].as_u64().unwrap() > 0, "{json}");
    assert_eq!(
        json["safety"]["faults"].as_array().unwrap().len(),
        0,
        "{json}"
    );
    assert!(
        json.get("tsr").is_none(),
        "no TSR quoted without ground truth"
    );

    // The simulated servos followed the policy's goals: the arm is not where it started.
    let mut args = vec!["robot", "status", "--port", port, "--calibration", cal];
    args.extend(timeout);
    let after = hymes(&args);
    assert_eq!(after.code, 0, "{}{}", after.stdout, after.stderr);
    let moved = ticks(&after.stdout);
    assert_eq!(moved.len(), 6);
    assert_ne!(
        moved, [2048; 6],
        "the policy moved the arm: {}",
        after.stdout
    );
}

#[test]
fn a_guided_calibration_driven_through_stdin_writes_lerobots_file() {
    let Some(mut bridge) = bridge::start("robot_calibrate", &IDS) else {
        return;
    };
    let dir = scratch("robot", "calibrate");
    let output = dir.join("made.json");
    for (id, m) in IDS.iter().zip([2300, 1800, 2100, 2600, 2048, 2200]) {
        bridge.control(&format!("set {id} present_position {m}"));
    }
    let mut child = Command::new(env!("CARGO_BIN_EXE_hymes"))
        .args([
            "robot",
            "calibrate",
            "--port",
            &bridge.pty,
            "--timeout-ms",
            "300",
        ])
        .arg("--output")
        .arg(&output)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    let mut wait_for = |text: &str| {
        let mut seen = String::new();
        loop {
            let mut line = String::new();
            assert!(
                stdout.read_line(&mut line).unwrap() > 0,
                "no {text:?} in {seen}"
            );
            seen += &line;
            if line.contains(text) {
                return seen;
            }
        }
    };
    wait_for("Step 1/2");
    writeln!(stdin).unwrap();
    wait_for("Step 2/2");
    let extremes = [
        (800, 3300),
        (700, 3400),
        (900, 3100),
        (850, 3200),
        (10, 4000),
        (2047, 3500),
    ];
    for (id, (lo, hi)) in IDS.iter().zip(extremes) {
        bridge.control(&format!("set {id} present_position {lo}"));
        std::thread::sleep(Duration::from_millis(150));
        bridge.control(&format!("set {id} present_position {hi}"));
        std::thread::sleep(Duration::from_millis(150));
    }
    writeln!(stdin).unwrap();
    let tail = wait_for("calibration written");
    assert!(child.wait().unwrap().success(), "{tail}");
    let made: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&output).unwrap()).unwrap();
    assert_eq!(made["shoulder_pan"]["homing_offset"], 253);
    assert_eq!(made["shoulder_pan"]["range_min"], 800);
    assert_eq!(made["gripper"]["range_max"], 3500);
    assert_eq!(made["wrist_roll"]["range_max"], 4095);
    // The servos hold what the file says: status takes it without --write-calibration.
    let status = hymes(&[
        "robot",
        "status",
        "--port",
        &bridge.pty,
        "--timeout-ms",
        "300",
        "--calibration",
        output.to_str().unwrap(),
    ]);
    assert_eq!(status.code, 0, "{}{}", status.stdout, status.stderr);
}

#[test]
fn a_port_that_does_not_exist_and_a_bad_calibration_are_refused_naming_them() {
    let dir = scratch("robot", "refused");
    let out = hymes(&["robot", "scan", "--port", "no/such/port"]);
    assert_eq!(out.code, 2);
    assert!(out.stderr.contains("no/such/port"), "{}", out.stderr);
    let bad = dir.join("bad.json");
    std::fs::write(&bad, "{\"gripper\": 3}").unwrap();
    let out = hymes(&[
        "robot",
        "status",
        "--port",
        "no/such/port",
        "--calibration",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(out.code, 2);
    assert!(out.stderr.contains("not LeRobot's JSON"), "{}", out.stderr);
}
