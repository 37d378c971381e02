//! The robot side against six simulated STS3215 servos (feetech-cli's model on a pty, through
//! python/feetech-bridge): calibration round trip, the guard refusing a jump, a bus that stops
//! answering (hold, typed fault), the watchdog. Needs HYMES_FEETECH=1 (scripts/test sets it);
//! skipped, saying so, without it.

#[path = "../../feetech/tests/support/bridge.rs"]
mod bridge;

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use hymes_env::{CameraView, Environment, Proprio, TaskSpec};
use hymes_feetech::control_table::{HOMING_OFFSET, PRESENT_POSITION};
use hymes_feetech::{Bus, BusConfig, open_serial};
use hymes_robot::{
    ArmError, Calibration, Calibrator, NoKeypoints, RobotConfig, RobotSimulator, RobotStats, So101,
    lock,
};

const IDS: [u8; 6] = [1, 2, 3, 4, 5, 6];

fn bus(pty: &str) -> Bus {
    let config = BusConfig {
        timeout: Duration::from_millis(300),
        attempts: 3,
    };
    Bus::new(open_serial(pty, 1_000_000).expect("the pty opens"), config)
}

/// A LeRobot-style file for the simulated servos: the middle pose at the servos' 2048.
const FILE: &str = r#"{
    "shoulder_pan": {"id": 1, "drive_mode": 0, "homing_offset": 0, "range_min": 1000, "range_max": 3096},
    "shoulder_lift": {"id": 2, "drive_mode": 0, "homing_offset": 0, "range_min": 900, "range_max": 3196},
    "elbow_flex": {"id": 3, "drive_mode": 0, "homing_offset": 0, "range_min": 950, "range_max": 3146},
    "wrist_flex": {"id": 4, "drive_mode": 0, "homing_offset": 0, "range_min": 1000, "range_max": 3096},
    "wrist_roll": {"id": 5, "drive_mode": 0, "homing_offset": 0, "range_min": 0, "range_max": 4095},
    "gripper": {"id": 6, "drive_mode": 0, "homing_offset": 0, "range_min": 2000, "range_max": 3400}
}"#;

fn vector(p: &Proprio, _view: &CameraView) -> Vec<f32> {
    p.joints_rad.iter().map(|v| *v as f32).collect()
}

fn task(step_limit: u32) -> TaskSpec {
    TaskSpec {
        id: "real-button-count".into(),
        category: "real".into(),
        instruction: "press the button two times".into(),
        episodes: 1,
        step_limit,
    }
}

fn simulator(arm: So101, config: RobotConfig) -> RobotSimulator {
    RobotSimulator {
        arm: Arc::new(Mutex::new(arm)),
        keypoints: Arc::new(NoKeypoints),
        policy_input: vector,
        config,
        stop: Arc::new(AtomicBool::new(false)),
        stats: Arc::new(Mutex::new(RobotStats::default())),
    }
}

#[test]
fn a_guided_calibration_round_trips_through_the_servos() {
    let Some(mut bridge) = bridge::start("calibration_round_trip", &IDS) else {
        return;
    };
    // The arm posed mid-range somewhere off the servos' own 2048.
    let middle = [2300, 1800, 2100, 2600, 2048, 2200];
    for (id, m) in IDS.iter().zip(middle) {
        bridge.control(&format!("set {id} present_position {m}"));
    }
    let mut b = bus(&bridge.pty);
    let mut calibrator = Calibrator::begin(&mut b, IDS).unwrap();
    let offsets = calibrator.record_middle(&mut b).unwrap();
    assert_eq!(offsets, middle.map(|m| m - 2047));
    assert_eq!(b.read(1, HOMING_OFFSET).unwrap(), 253, "written to EEPROM");
    assert_eq!(
        b.read(2, PRESENT_POSITION).unwrap(),
        2047,
        "the pose now reads mid-turn"
    );
    // Each joint through its range (the bridge moves the simulated horns).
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
        calibrator.sample(&mut b).unwrap();
        bridge.control(&format!("set {id} present_position {hi}"));
        calibrator.sample(&mut b).unwrap();
    }
    let calibration = calibrator.finish(&mut b).unwrap();
    assert_eq!(calibration.motors[0].range_min, 800);
    assert_eq!(calibration.motors[0].range_max, 3300);
    assert_eq!(
        (
            calibration.motors[4].range_min,
            calibration.motors[4].range_max
        ),
        (0, 4095)
    );
    // Written as LeRobot's JSON and read back, it drives the arm: an action out, the same in.
    let reread = Calibration::from_json(&calibration.to_json()).unwrap();
    assert_eq!(reread, calibration);
    let mut arm = So101::connect(b, reread, false).expect("the servos hold this calibration");
    let action = [0.3, -0.5, 0.2, 1.0, -1.0, 0.8];
    arm.command(&action).unwrap();
    let back = arm.read_action().unwrap();
    for (a, b) in action.iter().zip(back) {
        assert!((a - b).abs() < 0.003, "{action:?} -> {back:?}");
    }
}

#[test]
fn a_file_the_servos_do_not_hold_is_refused_unless_written() {
    let Some(bridge) = bridge::start("calibration_mismatch", &IDS) else {
        return;
    };
    let mut file = Calibration::from_json(FILE).unwrap();
    file.motors[2].homing_offset = 120;
    let e = So101::connect(bus(&bridge.pty), file, false).unwrap_err();
    assert!(
        matches!(
            e,
            ArmError::Mismatch {
                motor: "shoulder_pan",
                register: "Min_Position_Limit",
                ..
            }
        ),
        "{e}"
    );
    let mut arm = So101::connect(bus(&bridge.pty), file, true).unwrap();
    assert_eq!(arm.bus().read(3, HOMING_OFFSET).unwrap(), 120);
    drop(arm);
    So101::connect(bus(&bridge.pty), file, false).expect("now the servos hold it");
}

#[test]
fn the_environment_follows_rows_refuses_a_jump_and_holds_on_a_silent_bus() {
    let Some(mut bridge) = bridge::start("environment_faults", &IDS) else {
        return;
    };
    let arm = So101::connect(
        bus(&bridge.pty),
        Calibration::from_json(FILE).unwrap(),
        true,
    )
    .unwrap();
    let sim = simulator(arm, RobotConfig::default());
    let mut env = sim.start(&task(100)).unwrap();
    let start = env.hold();
    assert!(
        start[..5].iter().all(|v| v.abs() < 0.01),
        "mid-range is zero: {start:?}"
    );
    // A small move is followed: the simulated servos reach their goals.
    let mut row = start.clone();
    row[0] += 0.05;
    env.execute(&row);
    assert!((env.hold()[0] - row[0]).abs() < 0.003);
    assert_eq!(env.step_index(), 1);
    assert!(env.proprio().ee_position_m.iter().all(|v| v.is_finite()));
    // A jump is refused: nothing sent, the goals stay, the arm holds.
    let goals = lock(&sim.arm).goal_ticks().unwrap();
    let mut jump = env.hold();
    jump[1] += 1.0;
    env.execute(&jump);
    assert_eq!(lock(&sim.arm).goal_ticks().unwrap(), goals);
    assert!((env.hold()[1] - start[1]).abs() < 0.003);
    let stats = sim.stats();
    assert_eq!(stats.refused_rows, 1);
    assert!(
        stats.last_refusal.unwrap().contains("motor 1"),
        "names the motor"
    );
    // Beyond the reach but not a jump: clamped to it.
    let mut far = env.hold();
    far[2] += 0.3;
    env.execute(&far);
    assert!((env.hold()[2] - (start[2] + 0.1)).abs() < 0.003);
    assert_eq!(sim.stats().clamped_rows, 1);
    // The bus stops answering: a typed fault, the episode can execute nothing more.
    let before = env.hold();
    bridge.control("silent");
    let mut next = env.hold();
    next[0] += 0.02;
    env.execute(&next);
    let fault = env.fault().expect("a bus fault");
    assert!(fault.contains("no answer"), "{fault}");
    assert!(env.step_limit_reached());
    env.execute(&next);
    bridge.control("answer");
    // It held where it was last measured (the hold needs no answer: a sync write).
    let goals = lock(&sim.arm).goal_ticks().unwrap();
    let held = lock(&sim.arm)
        .calibration()
        .to_ticks(&before.try_into().unwrap());
    for (g, h) in goals.iter().zip(held) {
        assert!((g - h.unwrap()).abs() <= 1, "{goals:?} vs {held:?}");
    }
    assert_eq!(sim.stats().faults.len(), 1);
}

#[test]
fn the_watchdog_holds_a_stalled_arm_and_a_stop_ends_the_episode() {
    let Some(mut bridge) = bridge::start("watchdog", &IDS) else {
        return;
    };
    let arm = So101::connect(
        bus(&bridge.pty),
        Calibration::from_json(FILE).unwrap(),
        true,
    )
    .unwrap();
    let config = RobotConfig {
        watchdog: Duration::from_millis(200),
        ..RobotConfig::default()
    };
    let sim = simulator(arm, config);
    let mut env = sim.start(&task(100)).unwrap();
    env.execute(&env.hold());
    // Something moves the arm while nobody commands it (a push); the loop stalls.
    bridge.control("set 1 goal_position 2500");
    std::thread::sleep(Duration::from_millis(600));
    assert_eq!(sim.stats().watchdog_holds, 1, "held once per stall");
    let goal = lock(&sim.arm).goal_ticks().unwrap()[0];
    let present = lock(&sim.arm).read_ticks().unwrap()[0];
    assert_eq!(goal, present, "held where it is");
    // Ctrl-C: the next row holds and ends the episode.
    sim.stop.store(true, std::sync::atomic::Ordering::Relaxed);
    env.execute(&env.hold());
    assert!(env.fault().unwrap().contains("interrupted"));
}
