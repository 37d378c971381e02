//! Bounds on a program's totals rather than on one list or one call: values in all, error strings
//! and log lines (cut, escaped), host-side work charged as fuel, budgets per episode; and the
//! determinism of relaxed SIMD.

use std::time::Duration;

use hymes_runtime::smoke;
use hymes_runtime::types::Value;
use hymes_runtime::{Limits, ProgramError};

use crate::hostile::{load, relaxed};

/// Room to build a 14 MB value inside the guest.
fn roomy() -> Limits {
    Limits {
        memory_bytes: 256 << 20,
        fuel: 2_000_000_000,
        ..relaxed()
    }
}

/// No control character and no line-leading CI annotation.
fn assert_clean(text: &str) {
    assert!(!text.chars().any(char::is_control), "{text:?}");
    assert!(!text.trim_start().starts_with("::"), "{text:?}");
}

#[test]
fn relaxed_simd_gets_the_deterministic_answer_on_every_cpu() {
    let mut p = load("relaxed-simd", relaxed()).unwrap();
    let memory = p.init("NaN", &smoke::observation(0)).cloned().unwrap();
    let number = |name: &str| {
        memory
            .bindings
            .iter()
            .find(|b| b.name == name)
            .map(|b| b.value.clone())
    };
    // The strict instructions' answers: a NaN saturates to 0, an index past 15 selects 0. Natively
    // lowered, x86-64 gives i32::MIN and lane 0 (7).
    assert_eq!(number("trunc-nan"), Some(Value::Number(0.0)));
    assert_eq!(number("swizzle-16"), Some(Value::Number(0.0)));
}

#[test]
fn a_twenty_megabyte_init_error_is_cut_and_escaped() {
    let mut p = load("oversize", roomy()).unwrap();
    let e = p.init("error", &smoke::observation(0)).unwrap_err();
    let ProgramError::Refused { function, message } = &e else {
        panic!("expected a refusal, got {e:?}");
    };
    assert_eq!(*function, "init");
    assert!(message.len() <= 1024 + 40, "{} bytes", message.len());
    assert!(
        message
            .starts_with("\\u{3a}:error file=src/lib.rs,line=1::the robot is on fire\\n\\u{1b}[2J"),
        "{message}"
    );
    assert!(message.ends_with(" bytes cut)"), "{message}");
    assert_clean(message);
    assert_clean(&e.to_string());
    // The program goes on serving.
    p.init("behave", &smoke::observation(0)).unwrap();
}

#[test]
fn a_fourteen_megabyte_plan_within_every_list_cap_is_refused_by_its_total() {
    let mut p = load("oversize", roomy()).unwrap();
    let e = p.init("plan", &smoke::observation(0)).unwrap_err();
    let ProgramError::InvalidOutput {
        function,
        field,
        reason,
    } = &e
    else {
        panic!("expected invalid output, got {e:?}");
    };
    assert_eq!((*function, field.as_str()), ("init", "memory"));
    assert!(
        reason.ends_with("bytes in all, more than the cap of 262144"),
        "{reason}"
    );
    let bytes: usize = reason.split(' ').next().unwrap().parse().unwrap();
    assert!(bytes > 1700 * 2 * 4096, "{bytes}");
    assert!(p.memory().is_none());

    // 14 MB of bindings in an update's patch: refused, and the memory stays what it was.
    let mut p = load("oversize", roomy()).unwrap();
    let obs = smoke::observation(0);
    let before = p.init("patch", &obs).cloned().unwrap();
    let e = p.update(false, &obs).unwrap_err();
    assert!(
        matches!(&e, ProgramError::InvalidOutput { function: "update", field, .. } if field == "memory"),
        "{e:?}"
    );
    assert_eq!(p.memory(), Some(&before));
}

#[test]
fn log_lines_are_cut_escaped_and_their_bytes_charged_as_fuel() {
    // 64 lines of 1 MiB: 64 Mi fuel of host work, past the default 50 M budget of one call.
    let mut p = load("oversize", relaxed()).unwrap();
    let e = p.init("log", &smoke::observation(0)).unwrap_err();
    assert_eq!(
        e,
        ProgramError::OutOfFuel {
            function: "init",
            budget: 50_000_000
        }
    );
    // With fuel for it, the lines arrive cut to the string cap and escaped.
    let mut p = load("oversize", roomy()).unwrap();
    p.init("log", &smoke::observation(0)).unwrap();
    let stats = p.last_call();
    assert!(stats.fuel_used >= 64 << 20, "{}", stats.fuel_used);
    assert_eq!(stats.logs.len(), 64);
    for line in &stats.logs {
        assert!(line.message.len() <= 4096 + 40, "{}", line.message.len());
        assert!(line.message.capacity() <= 2 * (4096 + 40));
        assert!(
            line.message.starts_with("\\u{3a}:error"),
            "{}",
            line.message
        );
        assert_clean(&line.message);
    }
}

#[test]
fn an_episode_fuel_budget_ends_the_episode_and_the_next_starts_afresh() {
    const TASK: &str = "press the button twice";
    let obs = smoke::observation(0);
    let mut p = load("counting", relaxed()).unwrap();
    p.init(TASK, &obs).unwrap();
    let init_fuel = p.last_call().fuel_used;
    p.select(&obs, TASK).unwrap();
    let select_fuel = p.last_call().fuel_used;
    assert_eq!(p.episode_use().fuel, init_fuel + select_fuel);
    assert_eq!(p.episode_use().calls, 2);

    // Room for `init` and half a `select`: the select is cut short by the episode's budget.
    let budget = init_fuel + select_fuel / 2;
    let limits = Limits {
        episode_fuel: budget,
        ..relaxed()
    };
    let mut p = load("counting", limits).unwrap();
    p.init(TASK, &obs).unwrap();
    let e = p.select(&obs, TASK).unwrap_err();
    assert_eq!(
        e,
        ProgramError::EpisodeFuel {
            function: "select",
            budget
        }
    );
    assert!(e.ends_episode());
    assert_eq!(p.episode_use().fuel, budget);
    // Every later call of the episode is refused at once...
    assert_eq!(
        p.verify(&smoke::evidence(1)).unwrap_err(),
        ProgramError::EpisodeFuel {
            function: "verify",
            budget
        }
    );
    // ...and the next episode's instance starts with the whole budget.
    let mut next = p.instance();
    assert_eq!(next.episode_use().fuel, 0);
    next.init(TASK, &obs).unwrap();
}

#[test]
fn an_episode_deadline_ends_a_call_the_per_call_deadline_would_let_run() {
    let limits = Limits {
        fuel: u64::MAX / 4,
        episode_deadline: Duration::from_millis(100),
        ..relaxed()
    };
    let mut p = load("loop", limits).unwrap();
    let e = p.init("spin", &smoke::observation(0)).unwrap_err();
    assert_eq!(
        e,
        ProgramError::EpisodeDeadline {
            function: "init",
            limit: Duration::from_millis(100)
        }
    );
    assert!(p.episode_use().wall >= Duration::from_millis(100));
    assert_eq!(
        p.init("behave", &smoke::observation(0)).unwrap_err(),
        ProgramError::EpisodeDeadline {
            function: "init",
            limit: Duration::from_millis(100)
        }
    );
}
