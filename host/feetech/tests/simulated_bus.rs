//! The driver against feetech-cli's STS3215 model on a pty (python/feetech-bridge), with the
//! official SDK scservo_sdk talking to the same bus in the same test, so the bridge is known to
//! speak the real protocol. Needs HYMES_FEETECH=1 (scripts/test sets it); skipped, saying so,
//! without it.

#[path = "support/bridge.rs"]
mod bridge;

use std::time::Duration;

use hymes_feetech::control_table::{
    GOAL_POSITION, MODEL_NUMBER, PRESENT_POSITION, STS3215_MODEL, TORQUE_ENABLE,
};
use hymes_feetech::{Bus, BusConfig, BusError, Instruction, PacketError, open_serial};

const IDS: [u8; 6] = [1, 2, 3, 4, 5, 6];

fn bus(pty: &str) -> Bus {
    let config = BusConfig {
        // A python model on a shared machine answers in milliseconds, not microseconds.
        timeout: Duration::from_millis(300),
        attempts: 3,
    };
    Bus::new(open_serial(pty, 1_000_000).expect("the pty opens"), config)
}

#[test]
fn ping_read_write_sync_read_and_sync_write_against_the_model_and_the_official_sdk() {
    let Some(bridge) = bridge::start("simulated_bus", &IDS) else {
        return;
    };
    let mut bus = bus(&bridge.pty);
    for id in IDS {
        bus.ping(id).expect("a servo answers its ping");
        assert_eq!(
            bus.read(id, MODEL_NUMBER).unwrap(),
            i32::from(STS3215_MODEL)
        );
    }
    let absent = bus.ping(9).unwrap_err();
    assert!(
        matches!(
            absent.root(),
            BusError::Timeout {
                id: 9,
                instruction: Instruction::Ping,
                ..
            }
        ),
        "{absent}"
    );
    // Read / write: torque on, a goal, and the model's servo follows it.
    assert_eq!(bus.read(1, PRESENT_POSITION).unwrap(), 2048);
    bus.write(1, TORQUE_ENABLE, 1).unwrap();
    bus.write(1, GOAL_POSITION, 3000).unwrap();
    assert_eq!(bus.read(1, PRESENT_POSITION).unwrap(), 3000);
    // Sync write six goals, sync read them back.
    let goals = [1000, 1500, 2000, 2500, 3000, 3500];
    let values: Vec<(u8, i32)> = IDS.iter().copied().zip(goals).collect();
    bus.sync_write(GOAL_POSITION, &values).unwrap();
    assert_eq!(bus.sync_read(&IDS, PRESENT_POSITION).unwrap(), goals);

    // The official SDK on the same bus, while the driver keeps the port open: it reads what the
    // driver wrote, and writes a goal the driver then reads.
    let seen = bridge.python(
        r#"
import sys
from scservo_sdk import PortHandler, PacketHandler, GroupSyncRead, COMM_SUCCESS
port = PortHandler(sys.argv[1]); assert port.openPort(); port.setBaudRate(1000000)
ph = PacketHandler(0)
group = GroupSyncRead(port, ph, 56, 2)
for i in range(1, 7): group.addParam(i)
assert group.txRxPacket() == COMM_SUCCESS
print(" ".join(str(group.getData(i, 56, 2)) for i in range(1, 7)))
model, result, error = ph.ping(port, 4)
assert result == COMM_SUCCESS and model == 777, (model, result)
result, error = ph.write2ByteTxRx(port, 2, 42, 1234)
assert result == COMM_SUCCESS and error == 0
port.closePort()
"#,
    );
    let sdk: Vec<i32> = seen
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(sdk, goals, "scservo_sdk reads what the driver wrote");
    assert_eq!(bus.read(2, PRESENT_POSITION).unwrap(), 1234);
}

#[test]
fn a_corrupted_checksum_is_retried_then_an_error_and_a_silent_bus_times_out() {
    let Some(mut bridge) = bridge::start("corrupted_and_silent", &IDS) else {
        return;
    };
    let mut bus = bus(&bridge.pty);
    // One damaged answer: the retry reads the right value.
    bridge.control("corrupt 1");
    assert_eq!(bus.read(3, PRESENT_POSITION).unwrap(), 2048);
    // Every answer damaged: the driver gives up, naming the checksum.
    bridge.control("corrupt 100");
    let e = bus.read(3, PRESENT_POSITION).unwrap_err();
    assert!(
        matches!(&e, BusError::GaveUp { attempts: 3, last }
            if matches!(**last, BusError::Packet { id: 3, error: PacketError::Checksum { .. }, .. })),
        "{e}"
    );
    bridge.control("corrupt 0");
    assert_eq!(
        bus.sync_read(&IDS, PRESENT_POSITION).unwrap(),
        [2048; 6],
        "the bus recovers"
    );
    // A bus that stops answering: a timeout, after the retries.
    bridge.control("silent");
    let e = bus.sync_read(&IDS, PRESENT_POSITION).unwrap_err();
    assert!(
        matches!(&e, BusError::GaveUp { last, .. } if matches!(**last, BusError::Timeout { id: 1, .. })),
        "{e}"
    );
    bridge.control("answer");
    bus.ping(6).unwrap();
}
