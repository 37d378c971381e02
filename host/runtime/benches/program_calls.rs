//! One control step's program calls (select + verify + update) on the example counting program,
//! with a realistic memory (8 stages, 16 bindings, 16 counters, 16 latches) and observation
//! (16 keypoints). Run: `cargo bench -p hymes-runtime --bench program_calls`.
//!
//! `HYMES_BENCH_PROGRAM=<component>` benches another program at the same sizes: the Python port
//! of the counting program (`hymes build plugins-py/counting -o target/counting-py.wasm`), say.
//! Its code comes through the compiled-code cache (`$HYMES_CACHE_DIR`, else the user's), so only
//! the first run compiles it. Beside the calls: an instance's start (a fresh instance's `init`,
//! which instantiates it) and a cold start (load from a warm cache, instantiate, `init`, `select`).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use hymes_runtime::types::{
    Binding, Constraint, Counter, Evidence, Keypoint, Latch, Memory, Observation, Proprio,
    ProprioCheck, Stage, Steps, Target, Term, TermKind, Value, Vec3, Verification, Via,
};
use hymes_runtime::{CodeCache, Limits, Sandbox};

fn v(x: f64, y: f64, z: f64) -> Vec3 {
    Vec3 { x, y, z }
}

fn keypoints() -> Vec<Keypoint> {
    (0..16)
        .map(|i| Keypoint {
            name: if i == 0 {
                "button".into()
            } else {
                format!("object {i}")
            },
            position: v(
                0.15 + 0.01 * f64::from(i),
                -0.1 + 0.012 * f64::from(i),
                0.02,
            ),
            visible: i % 3 != 0,
            confidence: 0.9,
        })
        .collect()
}

fn memory() -> Memory {
    let stage = |i: u32| Stage {
        name: format!("press {}", i + 1),
        instruction: "press the button".into(),
        constraint: Constraint {
            terms: vec![
                Term {
                    kind: TermKind::Reach(Target::Keypoint("button".into())),
                    weight: 1.0,
                    steps: Steps::Last,
                },
                Term {
                    kind: TermKind::KeepAbove(0.01),
                    weight: 0.2,
                    steps: Steps::All,
                },
            ],
            custom: None,
        },
        verify: Verification {
            question: Some("Is the button pressed down right now?".into()),
            rule: vec![
                ProprioCheck::EeBelow(0.035),
                ProprioCheck::EeNear(Via {
                    target: Target::Keypoint("button".into()),
                    radius_m: 0.04,
                }),
            ],
            k: 3,
            w: 5,
        },
    };
    Memory {
        plan: (0..8).map(stage).collect(),
        active: 3,
        bindings: (0..16)
            .map(|i| Binding {
                name: format!("binding {i}"),
                value: Value::Point(v(0.1, 0.0, f64::from(i))),
            })
            .collect(),
        counters: (0..16)
            .map(|i| Counter {
                name: format!("counter {i}"),
                value: i,
            })
            .collect(),
        latches: (0..16)
            .map(|i| Latch {
                name: format!("latch {i}"),
                value: i % 2 == 0,
            })
            .collect(),
    }
}

fn proprio() -> Proprio {
    Proprio {
        joints_rad: vec![0.1, -0.4, 0.8, 0.3, 0.0],
        ee_position: v(0.2, 0.02, 0.1),
        gripper: 0.2,
    }
}

fn observation() -> Observation {
    Observation {
        step: 40,
        time_s: 4.0,
        proprio: proprio(),
        keypoints: keypoints(),
        cue: None,
    }
}

fn evidence() -> Evidence {
    Evidence {
        step: 40,
        proprio: vec![proprio(); 5],
        chunks: vec![],
        keypoints: keypoints(),
        vlm: None,
    }
}

fn bench(c: &mut Criterion) {
    let path = std::env::var_os("HYMES_BENCH_PROGRAM")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| hymes_tests::fixtures().path("counting"));
    let bytes = std::fs::read(&path).expect("the benched component");
    eprintln!(
        "program {} ({} KiB)",
        path.display(),
        bytes.len().div_ceil(1024)
    );
    let cache = match CodeCache::from_env() {
        Ok(Some(cache)) => cache,
        _ => CodeCache::temporary().expect("a temporary code cache"),
    };
    // Per-call costs, measured over millions of calls on one instance: no episode budget applies,
    // and a generous deadline (a shared machine can hold a call off its core past 200 ms).
    let limits = Limits {
        deadline: std::time::Duration::from_secs(60),
        episode_fuel: u64::MAX,
        episode_deadline: std::time::Duration::MAX,
        ..Limits::default()
    };
    let sandbox = Sandbox::new(limits.clone()).expect("sandbox");
    let mut program = sandbox.load_cached(&bytes, &cache).expect("load");
    let (memory, obs, evidence) = (memory(), observation(), evidence());
    let instruction = "press the button eight times";
    eprintln!(
        "interface hymes:program@{} (0.1.0 sends the whole memory every call, 0.2.0 and newer what changed)",
        program.info().interface
    );

    // Fuel is deterministic: print it once beside the timings. The first call after
    // `set_memory` sends the memory; the first update writes the latches the program keeps; the
    // second round is what every later control step pays.
    program.set_memory(memory.clone()).expect("memory");
    program.select(&obs, instruction).expect("select");
    let sent_fuel = program.last_call().fuel_used;
    program.verify(&evidence).expect("verify");
    program.update(false, &obs).expect("update");
    let first_update_fuel = program.last_call().fuel_used;
    program.select(&obs, instruction).expect("select");
    let select_fuel = program.last_call().fuel_used;
    program.verify(&evidence).expect("verify");
    let verify_fuel = program.last_call().fuel_used;
    program.update(false, &obs).expect("update");
    let update_fuel = program.last_call().fuel_used;
    eprintln!(
        "fuel per call: select {select_fuel} ({sent_fuel} with the memory sent), \
         verify {verify_fuel}, update {update_fuel} ({first_update_fuel} the first time, \
         latches written)"
    );
    let mut group = c.benchmark_group("program_calls");
    group.bench_function("select", |b| {
        b.iter(|| {
            program
                .select(black_box(&obs), instruction)
                .expect("select")
        })
    });
    group.bench_function("verify", |b| {
        b.iter(|| program.verify(black_box(&evidence)).expect("verify"))
    });
    group.bench_function("update", |b| {
        b.iter(|| {
            program.update(false, black_box(&obs)).expect("update");
        })
    });
    group.bench_function("step (select + verify + update)", |b| {
        b.iter(|| {
            program.select(&obs, instruction).expect("select");
            program.verify(&evidence).expect("verify");
            program.update(false, &obs).expect("update");
        })
    });
    // The same calls on the memory the program builds itself (`init` on the instruction, not
    // `set_memory`): what an episode's steps cost, its own bookkeeping included (the counting
    // program tracks the button's position at every update, so each patch carries bindings and
    // counters).
    let mut own = program.instance();
    own.init(instruction, &obs).expect("init");
    for _ in 0..3 {
        own.select(&obs, instruction).expect("select");
        own.verify(&evidence).expect("verify");
        own.update(false, &obs).expect("update");
    }
    group.bench_function("step, the program's own memory", |b| {
        b.iter(|| {
            own.select(&obs, instruction).expect("select");
            own.verify(&evidence).expect("verify");
            own.update(false, &obs).expect("update");
        })
    });
    let obs0 = observation();
    group.bench_function("instantiate + init", |b| {
        b.iter(|| {
            let mut fresh = program.instance();
            fresh.init(instruction, black_box(&obs0)).expect("init");
        })
    });
    group.bench_function(
        "cold start (load from a warm cache, instantiate, init, select)",
        |b| {
            b.iter(|| {
                let mut cold = sandbox.load_cached(&bytes, &cache).expect("load");
                cold.init(instruction, black_box(&obs0)).expect("init");
                cold.select(&obs0, instruction).expect("select");
            })
        },
    );
    group.bench_function(
        "select, memory sent again (after set_memory or a trap)",
        |b| {
            b.iter(|| {
                program.set_memory(memory.clone()).expect("memory");
                program
                    .select(black_box(&obs), instruction)
                    .expect("select")
            })
        },
    );
    let fresh = Limits {
        fresh_store_per_call: true,
        ..limits
    };
    let mut isolated = Sandbox::new(fresh)
        .expect("sandbox")
        .load_cached(&bytes, &cache)
        .expect("load");
    isolated.set_memory(memory.clone()).expect("memory");
    group.bench_function("select, fresh store per call", |b| {
        b.iter(|| {
            isolated
                .select(black_box(&obs), instruction)
                .expect("select")
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
