//! Sandbox behaviour beyond the hostile fixtures: deterministic randomness, per-call reset, logs.

use hymes_runtime::smoke;
use hymes_runtime::{Limits, Sandbox};
use hymes_tests::fixtures;

#[test]
fn hashmap_programs_run_deterministically() {
    let sandbox = Sandbox::new(crate::hostile::relaxed()).unwrap();
    let bytes = fixtures().bytes("hashmap");
    let instruction = "put the butter and the cream cheese on plate two";
    let first_order = |limits: Limits| {
        let mut p = Sandbox::new(limits).unwrap().load(&bytes).unwrap();
        p.init(instruction, &smoke::observation(0))
            .cloned()
            .unwrap()
            .plan[0]
            .instruction
            .clone()
    };
    // A fresh instance sees the same random stream on every machine and every run.
    assert_eq!(
        first_order(crate::hostile::relaxed()),
        first_order(crate::hostile::relaxed())
    );
    // With a fresh store per call, every call is a pure function of its arguments, even for a
    // program whose std keeps state in statics (RandomState advances its keys per map).
    let fresh = Limits {
        fresh_store_per_call: true,
        ..crate::hostile::relaxed()
    };
    let mut p = Sandbox::new(fresh.clone()).unwrap().load(&bytes).unwrap();
    let a = p
        .init(instruction, &smoke::observation(0))
        .cloned()
        .unwrap();
    let b = p
        .init(instruction, &smoke::observation(0))
        .cloned()
        .unwrap();
    assert_eq!(a, b);
    assert_eq!(a.plan[0].instruction, first_order(fresh));
    let mut p = sandbox.load(&bytes).unwrap();
    assert!(
        p.info()
            .imports
            .iter()
            .any(|i| i.starts_with("wasi:random/")),
        "{:?}",
        p.info().imports
    );
    p.init(instruction, &smoke::observation(0))
        .cloned()
        .unwrap();
}

#[test]
fn program_logs_reach_the_host_and_fuel_is_counted() {
    let mut p = crate::hostile::load("counting", crate::hostile::relaxed()).unwrap();
    let obs = smoke::observation(0);
    p.init("press the button twice", &obs).unwrap();
    assert!(p.last_call().fuel_used > 0);
    let next = p.update(true, &obs).cloned().unwrap();
    let logs = &p.last_call().logs;
    assert_eq!(logs.len(), 1, "{logs:?}");
    assert_eq!(logs[0].message, "repetition 1 of 2");
    assert_eq!(next.counter_value("done"), Some(1));
}

trait CounterValue {
    fn counter_value(&self, name: &str) -> Option<i64>;
}

impl CounterValue for hymes_runtime::types::Memory {
    fn counter_value(&self, name: &str) -> Option<i64> {
        self.counters
            .iter()
            .find(|c| c.name == name)
            .map(|c| c.value)
    }
}

#[test]
fn program_reward_is_called_and_checked() {
    use hymes_runtime::types::{Trajectory, Vec3};
    let trajectory = Trajectory {
        ee: vec![
            Vec3 {
                x: 0.2,
                y: 0.0,
                z: 0.1
            };
            3
        ],
        gripper: vec![1.0; 3],
    };
    let mut p = crate::hostile::load("huge-list", crate::hostile::relaxed()).unwrap();
    assert!(p.has_reward());
    let r = p.reward("r", &[1.0], &trajectory).unwrap();
    assert_eq!(r.grad_ee.len(), 3);
    // The SDK's default reward declines, and the host says so.
    let mut counting = crate::hostile::load("counting", crate::hostile::relaxed()).unwrap();
    let e = counting.reward("pour", &[], &trajectory).unwrap_err();
    assert_eq!(e.kind(), "refused");
    assert!(e.to_string().contains("supplies no reward"), "{e}");
}
