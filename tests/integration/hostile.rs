//! Every hostile fixture: its typed error, the bound it hit, and that the host goes on serving a
//! good program in the same process afterwards (and the same program, once it behaves).

use std::time::Duration;

use hymes_runtime::smoke;
use hymes_runtime::{Limits, Program, ProgramError, Sandbox};
use hymes_tests::fixtures;

/// A deadline no test machine misses, for tests about the other bounds (tests run in parallel on
/// two cores, so a call may wait a long time for a core).
const RELAXED: Duration = Duration::from_secs(60);

/// The default limits with a [`RELAXED`] deadline.
pub(crate) fn relaxed() -> Limits {
    Limits {
        deadline: RELAXED,
        ..Limits::default()
    }
}

/// Load fixture `name` in a sandbox with `limits`.
pub(crate) fn load(name: &str, limits: Limits) -> Result<Program, ProgramError> {
    Sandbox::new(limits)
        .expect("sandbox")
        .load(&fixtures().bytes(name))
}

fn init(
    program: &mut Program,
    instruction: &str,
) -> Result<hymes_runtime::types::Memory, ProgramError> {
    program.init(instruction, &smoke::observation(0)).cloned()
}

/// After a hostile call: the same program serves a benign call (fresh store), and a good program
/// loaded in the same process runs all four functions.
fn then_serves_good(program: &mut Program) {
    let memory = init(program, "behave").expect("the same program works after its trap");
    assert_eq!(memory.plan.len(), 1);
    let mut good = load("counting", relaxed()).expect("counting loads");
    let obs = smoke::observation(0);
    let memory = good
        .init("press the button twice", &obs)
        .cloned()
        .expect("init");
    // two presses, then the arm back at rest
    assert_eq!(memory.plan.len(), 3);
    good.select(&obs, "press the button twice").expect("select");
    good.verify(&smoke::evidence(1)).expect("verify");
    let next = good.update(true, &obs).cloned().expect("update");
    assert_eq!(next.active, 1);
}

#[test]
fn infinite_loop_runs_out_of_fuel() {
    let limits = Limits {
        fuel: 5_000_000,
        deadline: RELAXED,
        ..relaxed()
    };
    let mut p = load("loop", limits).unwrap();
    let e = init(&mut p, "spin").unwrap_err();
    assert_eq!(
        e,
        ProgramError::OutOfFuel {
            function: "init",
            budget: 5_000_000
        }
    );
    assert!(
        p.last_call().fuel_used >= 5_000_000,
        "used {}",
        p.last_call().fuel_used
    );
    then_serves_good(&mut p);
}

#[test]
fn infinite_loop_with_unbounded_fuel_hits_the_deadline() {
    let limits = Limits {
        fuel: u64::MAX / 4,
        deadline: Duration::from_millis(50),
        ..relaxed()
    };
    let mut p = load("loop", limits).unwrap();
    let started = std::time::Instant::now();
    let e = init(&mut p, "spin").unwrap_err();
    assert_eq!(
        e,
        ProgramError::Deadline {
            function: "init",
            limit: Duration::from_millis(50)
        }
    );
    // Bounded: far below a hang, whatever the machine's load.
    assert!(started.elapsed() < Duration::from_secs(20));
    then_serves_good(&mut p);
}

#[test]
fn allocation_bomb_hits_the_memory_limit() {
    let limits = Limits {
        memory_bytes: 16 << 20,
        ..relaxed()
    };
    let mut p = load("alloc-bomb", limits).unwrap();
    let e = init(&mut p, "hoard").unwrap_err();
    assert_eq!(
        e,
        ProgramError::MemoryLimit {
            function: "init",
            limit_bytes: 16 << 20
        }
    );
    assert!(p.last_call().memory_bytes <= 16 << 20);
    then_serves_good(&mut p);
}

#[test]
fn unbounded_recursion_overflows_the_stack() {
    let limits = Limits {
        stack_bytes: 256 << 10,
        ..relaxed()
    };
    let mut p = load("recursion", limits).unwrap();
    let e = init(&mut p, "descend").unwrap_err();
    assert_eq!(
        e,
        ProgramError::StackOverflow {
            function: "init",
            limit_bytes: 256 << 10
        }
    );
    then_serves_good(&mut p);
}

#[test]
fn panic_is_reported_with_its_message() {
    let mut p = load("panic", relaxed()).unwrap();
    let e = init(&mut p, "lose it").unwrap_err();
    match &e {
        ProgramError::Panic {
            function: "init",
            message,
        } => {
            assert!(message.starts_with("the plan is lost at "), "{message}");
        }
        other => panic!("expected a panic, got {other:?}"),
    }
    then_serves_good(&mut p);
}

#[test]
fn ten_million_element_list_is_refused() {
    // Under the default 64 MiB cap the 80 MB list cannot even be built...
    let mut p = load("huge-list", relaxed()).unwrap();
    let e = init(&mut p, "flood").unwrap_err();
    assert_eq!(
        e,
        ProgramError::MemoryLimit {
            function: "init",
            limit_bytes: 64 << 20
        }
    );
    then_serves_good(&mut p);
    // ...and with room and fuel to build it, the list cap refuses it, naming the field.
    let limits = Limits {
        memory_bytes: 256 << 20,
        fuel: 2_000_000_000,
        deadline: RELAXED,
        ..relaxed()
    };
    let mut p = load("huge-list", limits).unwrap();
    let e = init(&mut p, "flood").unwrap_err();
    assert_eq!(
        e,
        ProgramError::InvalidOutput {
            function: "init",
            field: "memory.plan[0].constraint.custom.params".into(),
            reason: "10000000 entries, more than the cap of 4096".into(),
        }
    );
    then_serves_good(&mut p);
}

#[test]
fn nan_and_inf_in_a_constraint_are_refused() {
    let mut p = load("nan", relaxed()).unwrap();
    let obs = smoke::observation(0);
    init(&mut p, "reach").unwrap();
    let e = p.select(&obs, "nan").unwrap_err();
    assert_eq!(
        e,
        ProgramError::InvalidOutput {
            function: "select",
            field: "constraint.terms[0].kind.y".into(),
            reason: "NaN is not a finite number".into(),
        }
    );
    let e = p.select(&obs, "inf").unwrap_err();
    assert_eq!(
        e,
        ProgramError::InvalidOutput {
            function: "select",
            field: "constraint.terms[0].weight".into(),
            reason: "inf is not a finite number".into(),
        }
    );
    p.select(&obs, "behave").expect("a sound constraint passes");
    then_serves_good(&mut p);
}

fn forbidden(name: &str) -> Vec<String> {
    match load(name, relaxed()) {
        Err(ProgramError::ForbiddenImport { imports }) => imports,
        other => panic!("expected a forbidden import, got {other:?}"),
    }
}

#[test]
fn wasi_filesystem_import_is_refused_at_load() {
    let imports = forbidden("wasi-fs");
    assert!(
        imports.iter().any(|i| i.starts_with("wasi:filesystem/")),
        "{imports:?}"
    );
    then_serves_good(&mut load("loop", relaxed()).unwrap());
}

#[test]
fn wasi_sockets_import_is_refused_at_load() {
    let imports = forbidden("wasi-sockets");
    assert!(
        imports.iter().any(|i| i.starts_with("wasi:sockets/tcp")),
        "{imports:?}"
    );
    then_serves_good(&mut load("loop", relaxed()).unwrap());
}

#[test]
fn wall_clock_import_is_refused_at_load() {
    let imports = forbidden("clock");
    assert!(
        imports.iter().any(|i| i.starts_with("wasi:clocks/")),
        "{imports:?}"
    );
}

#[test]
fn component_for_another_interface_version_is_refused_naming_both() {
    let e = load("other-version", relaxed()).unwrap_err();
    assert_eq!(
        e,
        ProgramError::InterfaceMismatch {
            found: "hymes:program@9.0.0".into(),
            supported:
                "hymes:program@0.1.x, hymes:program@0.2.x, hymes:program@0.3.x, hymes:program@0.4.x"
                    .into(),
        }
    );
    assert_eq!(
        e.to_string(),
        "interface mismatch: the program implements hymes:program@9.0.0, this host supports hymes:program@0.1.x, hymes:program@0.2.x, hymes:program@0.3.x, hymes:program@0.4.x"
    );
}

fn malformed(bytes: &[u8]) -> String {
    match Sandbox::new(relaxed()).unwrap().load(bytes) {
        Err(ProgramError::Malformed { reason }) => reason,
        other => panic!("expected malformed, got {other:?}"),
    }
}

#[test]
fn core_module_is_refused() {
    // The smallest valid core module: magic and version 1, no sections.
    let reason = malformed(b"\0asm\x01\0\0\0");
    assert!(
        reason.contains("core WebAssembly module, not a component"),
        "{reason}"
    );
}

/// xorshift64*: reproducible "random" bytes without a dependency.
fn random_bytes(seed: u64, len: usize) -> Vec<u8> {
    let mut s = seed;
    (0..len)
        .map(|_| {
            s ^= s >> 12;
            s ^= s << 25;
            s ^= s >> 27;
            (s.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 56) as u8
        })
        .collect()
}

#[test]
fn random_bytes_are_refused() {
    for seed in 1..=20 {
        let bytes = random_bytes(seed, 4096);
        assert!(malformed(&bytes).contains("no \\0asm header"));
        // Behind a valid component header, the parser must refuse them just the same.
        let mut framed = b"\0asm\x0d\0\x01\0".to_vec();
        framed.extend_from_slice(&bytes);
        malformed(&framed);
    }
}

#[test]
fn truncated_component_is_refused() {
    let bytes = fixtures().bytes("counting");
    for keep in [9, 100, bytes.len() / 3, bytes.len() / 2, bytes.len() - 1] {
        let reason = malformed(&bytes[..keep]);
        assert!(!reason.is_empty());
    }
    then_serves_good(&mut load("loop", relaxed()).unwrap());
}

#[test]
fn oversized_file_is_refused_before_compiling() {
    let limits = Limits {
        max_component_bytes: 1024,
        ..relaxed()
    };
    let e = Sandbox::new(limits)
        .unwrap()
        .load(&fixtures().bytes("counting"))
        .unwrap_err();
    match e {
        ProgramError::Malformed { reason } => {
            assert!(reason.contains("more than the 1024-byte limit"), "{reason}")
        }
        other => panic!("expected malformed, got {other:?}"),
    }
}
