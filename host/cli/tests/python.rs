//! Python memory programs: `hymes build` of a folder with an `app.py` (componentize-py
//! `--stub-wasi`), the same sandbox guarantees as a Rust program (each hostile fixture of
//! tests/fixtures-py a typed error, the host serving the next call), determinism across instances,
//! the SDK's declared rules split by source as the Rust SDK's, and the Python port of the counting
//! program giving the Rust one's episodes.
//!
//! componentize-py comes from `$HYMES_COMPONENTIZE_PY` (scripts/test may hand it over) or from
//! scripts/setup-componentize-py, run here (a pinned venv, once per machine); when it cannot be
//! installed these tests print why and pass without running. Each program is built once per test
//! binary (11-15 s each), and again only when its sources changed, and its compiled code (12-19 s
//! to compile) kept in the tests' code cache. The bench-row test needs ONNX Runtime (scripts/setup-onnxruntime), as the other `run`
//! tests do.

#![allow(clippy::unwrap_used)]

mod support;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};

use hymes_runtime::{CodeCache, Limits, Program, ProgramError, Sandbox, smoke};
use hymes_tests::{fixtures, workspace_root};
use serde_json::Value;
use support::{code_cache, hymes, hymes_env};

/// The Python programs these tests build, by name, with their folders.
const PROGRAMS: &[(&str, &str)] = &[
    ("hostile", "tests/fixtures-py/hostile"),
    ("determinism", "tests/fixtures-py/determinism"),
    ("rules", "tests/fixtures-py/rules"),
    ("counting", "plugins-py/counting"),
    ("press", "sdk/python/examples/press"),
    // plugins-py/counting asking for interface 0.3.0 (keypoints as records, not columns), written
    // by `counting_on_0_3_0`: the SDK serves both.
    (
        "counting-0.3.0",
        "target/fixtures/python-src/counting-0.3.0",
    ),
];

/// plugins-py/counting, the same module but for its interface line, as a program for 0.3.0.
fn counting_on_0_3_0() -> Option<PathBuf> {
    let root = workspace_root();
    let source = std::fs::read_to_string(root.join("plugins-py/counting/app.py")).unwrap();
    let app = source.replacen("# hymes: interface 0.4.0", "# hymes: interface 0.3.0", 1);
    assert_ne!(
        app, source,
        "plugins-py/counting names its interface on its first line"
    );
    let dir = root.join("target/fixtures/python-src/counting-0.3.0");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("app.py");
    // Rewritten only when it changed: the build is skipped while the sources' digest holds.
    if std::fs::read_to_string(&path).ok().as_deref() != Some(app.as_str()) {
        std::fs::write(&path, app).unwrap();
    }
    program_path("counting-0.3.0")
}

/// componentize-py, or why there is none.
fn componentize_py() -> Result<PathBuf, String> {
    if let Some(path) = std::env::var_os("HYMES_COMPONENTIZE_PY").filter(|p| !p.is_empty()) {
        return Ok(PathBuf::from(path));
    }
    let script = workspace_root().join("scripts/setup-componentize-py");
    let out = Command::new(&script)
        .output()
        .map_err(|e| format!("cannot run {}: {e}", script.display()))?;
    if !out.status.success() {
        return Err(format!(
            "scripts/setup-componentize-py failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let path = stdout.lines().last().unwrap_or_default().trim();
    if path.is_empty() {
        return Err("scripts/setup-componentize-py printed no path".into());
    }
    Ok(PathBuf::from(path))
}

/// What a Python program's component is made of: its folder's Python files, the SDK and the
/// interface (both embedded in `hymes`), and the componentize-py pin. A component built from the
/// same is not built again (a build takes 11-15 s, its compile into the code cache 12-19 s, more
/// on a loaded machine).
fn sources_digest(dir: &Path) -> String {
    use sha2::{Digest, Sha256};
    let root = workspace_root();
    let mut files = Vec::new();
    for folder in [dir.to_path_buf(), root.join("sdk/python/hymes_sdk")] {
        let mut here: Vec<PathBuf> = std::fs::read_dir(&folder)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "py" || e == "toml"))
            .collect();
        here.sort();
        files.extend(here);
    }
    files.push(root.join("wit/v0.4.0/program.wit"));
    files.push(root.join("sdk/python/build-requirements.txt"));
    files.push(root.join("host/cli/src/build_python.rs"));
    let mut hash = Sha256::new();
    for f in files {
        hash.update(
            f.strip_prefix(&root)
                .unwrap_or(&f)
                .to_string_lossy()
                .as_bytes(),
        );
        hash.update(std::fs::read(&f).unwrap());
    }
    hash.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// componentize-py (set up once per test binary), or `None`, having said why not.
fn tool() -> Option<&'static PathBuf> {
    static TOOL: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    match TOOL.get_or_init(componentize_py) {
        Ok(tool) => Some(tool),
        Err(why) => {
            eprintln!("skipping: no componentize-py ({why})");
            None
        }
    }
}

/// The Python program `name` built (once per test binary, and only when its sources changed
/// since the last build), or `None`, having said why, when componentize-py is unavailable.
fn program_path(name: &str) -> Option<PathBuf> {
    static BUILT: Mutex<BTreeMap<String, PathBuf>> = Mutex::new(BTreeMap::new());
    let tool = tool()?;
    // One build at a time: each takes both cores for a while.
    let mut built = BUILT.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(path) = built.get(name) {
        return Some(path.clone());
    }
    let dir = PROGRAMS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, dir)| workspace_root().join(dir))
        .unwrap_or_else(|| panic!("no Python program {name}"));
    let out = workspace_root().join("target/fixtures/python");
    std::fs::create_dir_all(&out).unwrap();
    let wasm = out.join(format!("{name}.wasm"));
    let stamp = out.join(format!("{name}.sources"));
    let digest = sources_digest(&dir);
    let fresh = wasm.is_file() && std::fs::read_to_string(&stamp).is_ok_and(|d| d == digest);
    if !fresh {
        let run = hymes_env(
            &[
                "build".as_ref(),
                dir.as_os_str(),
                "-o".as_ref(),
                wasm.as_os_str(),
            ],
            &[("HYMES_COMPONENTIZE_PY", tool.to_str().unwrap())],
        );
        assert_eq!(
            run.code,
            0,
            "hymes build {}: {}{}",
            dir.display(),
            run.stdout,
            run.stderr
        );
        std::fs::write(&stamp, &digest).unwrap();
    }
    built.insert(name.to_string(), wasm.clone());
    Some(wasm)
}

/// Load the built program `name` with `limits`, its code through the tests' cache.
fn load(name: &str, limits: Limits) -> Option<Result<Program, ProgramError>> {
    let path = program_path(name)?;
    let cache = CodeCache::open(code_cache()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    Some(Sandbox::new(limits).unwrap().load_cached(&bytes, &cache))
}

/// A deadline no loaded test machine misses, for tests about the other bounds.
fn relaxed() -> Limits {
    Limits {
        deadline: std::time::Duration::from_secs(60),
        ..Limits::default()
    }
}

fn init(
    program: &mut Program,
    instruction: &str,
) -> Result<hymes_runtime::types::Memory, ProgramError> {
    program.init(instruction, &smoke::observation(0)).cloned()
}

/// After a hostile call: the same program serves a benign call.
fn then_serves(program: &mut Program) {
    let memory = init(program, "behave").expect("the program works after its failed call");
    assert_eq!(memory.plan.len(), 1);
    program
        .select(&smoke::observation(1), "behave")
        .expect("select after the failed call");
}

fn refused(e: &ProgramError) -> &str {
    match e {
        ProgramError::Refused { message, .. } => message,
        other => panic!("expected the call's error, got {other:?}"),
    }
}

#[test]
fn a_python_program_builds_and_checks() {
    let Some(path) = program_path("press") else {
        return;
    };
    let bytes = std::fs::read(&path).unwrap();
    // The component imports nothing but hymes:program (componentize-py's --stub-wasi).
    let run = hymes(&["check".as_ref(), path.as_os_str()]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    assert!(run.stdout.contains("hymes:program@0.4.0"), "{}", run.stdout);
    assert!(bytes.len() > 1 << 20, "a Python component carries CPython");
}

#[test]
fn the_press_example_counts_presses() {
    let Some(p) = load("press", relaxed()) else {
        return;
    };
    let mut p = p.unwrap();
    let memory = init(&mut p, "press the button three times").unwrap();
    assert_eq!(memory.plan.len(), 3);
    assert_eq!(memory.counters[0].name, "target");
    assert_eq!(memory.counters[0].value, 3);
    let obs = smoke::observation(1);
    let c = p.select(&obs, "press the button three times").unwrap();
    assert_eq!(c.terms.len(), 1);
    let next = p.update(true, &obs).cloned().unwrap();
    assert_eq!(next.active, 1);
    assert!(
        next.counters
            .iter()
            .any(|c| c.name == "presses" && c.value == 1)
    );
    // No count: the program's own error, as it raised it.
    let e = init(&mut p, "press the button").unwrap_err();
    assert_eq!(refused(&e), "no count in the instruction");
}

#[test]
fn an_infinite_loop_runs_out_of_fuel() {
    let limits = Limits {
        fuel: 20_000_000,
        ..relaxed()
    };
    let Some(p) = load("hostile", limits) else {
        return;
    };
    let mut p = p.unwrap();
    let e = init(&mut p, "spin").unwrap_err();
    assert_eq!(
        e,
        ProgramError::OutOfFuel {
            function: "init",
            budget: 20_000_000
        }
    );
    then_serves(&mut p);
}

#[test]
fn an_allocation_bomb_hits_the_memory_limit() {
    let limits = Limits {
        memory_bytes: 48 << 20,
        fuel: 2_000_000_000,
        ..relaxed()
    };
    let Some(p) = load("hostile", limits) else {
        return;
    };
    let mut p = p.unwrap();
    match init(&mut p, "hoard").unwrap_err() {
        ProgramError::MemoryLimit {
            function: "init",
            limit_bytes,
        } => assert_eq!(limit_bytes, 48 << 20),
        // CPython may see the failed allocation first: a MemoryError, as the call's error.
        ProgramError::Refused { message, .. } => {
            assert!(message.starts_with("MemoryError"), "{message}")
        }
        other => panic!("expected the memory limit, got {other:?}"),
    }
    then_serves(&mut p);
}

#[test]
fn unbounded_recursion_is_a_recursion_error_with_its_traceback() {
    let limits = Limits {
        fuel: 2_000_000_000,
        ..relaxed()
    };
    let Some(p) = load("hostile", limits) else {
        return;
    };
    let mut p = p.unwrap();
    match init(&mut p, "descend").unwrap_err() {
        ProgramError::Refused { message, .. } => {
            assert!(message.starts_with("RecursionError"), "{message}");
            assert!(message.contains("in descend"), "{message}");
        }
        ProgramError::StackOverflow {
            function: "init", ..
        } => {}
        other => panic!("expected a recursion error, got {other:?}"),
    }
    then_serves(&mut p);
}

#[test]
fn a_huge_return_value_is_refused() {
    let Some(p) = load("hostile", relaxed()) else {
        return;
    };
    let mut p = p.unwrap();
    // 10 million terms: 80 MB of list is not built within a call's fuel (or its memory)...
    match init(&mut p, "flood").unwrap_err() {
        ProgramError::OutOfFuel {
            function: "init", ..
        }
        | ProgramError::MemoryLimit {
            function: "init", ..
        } => {}
        ProgramError::Refused { message, .. } if message.starts_with("MemoryError") => {}
        other => panic!("expected the fuel or memory bound, got {other:?}"),
    }
    then_serves(&mut p);
    // ...and 5,000, given the fuel to build and hand them over (a call's 50 M is not enough),
    // are refused by the list cap, naming the field.
    let limits = Limits {
        fuel: 2_000_000_000,
        ..relaxed()
    };
    let mut p = load("hostile", limits).unwrap().unwrap();
    let e = init(&mut p, "spill").unwrap_err();
    assert_eq!(
        e,
        ProgramError::InvalidOutput {
            function: "init",
            field: "memory.plan[0].constraint.terms".into(),
            reason: "5000 entries, more than the cap of 4096".into(),
        }
    );
    then_serves(&mut p);
}

#[test]
fn an_exception_is_the_calls_error_with_its_traceback() {
    let Some(p) = load("hostile", relaxed()) else {
        return;
    };
    let mut p = p.unwrap();
    let e = init(&mut p, "boom").unwrap_err();
    let message = refused(&e);
    assert!(
        message.starts_with("ZeroDivisionError: division by zero"),
        "{message}"
    );
    // The frame and its source line: linecache serves what it read at build time.
    assert!(message.contains("app.py\", line"), "{message}");
    assert!(message.contains("in init"), "{message}");
    assert!(message.contains("1 / 0"), "{message}");
    then_serves(&mut p);
}

#[test]
fn sockets_files_and_clocks_are_typed_errors_and_the_next_call_is_served() {
    let Some(p) = load("hostile", relaxed()) else {
        return;
    };
    let mut p = p.unwrap();
    // Each one the SDK's error with its traceback (CPython 3.14 places `^^^` markers by parsing
    // source fragments, and a fragment that does not parse made CPython open a file: a trap. The
    // SDK turns the markers off.)
    for (instruction, said) in [
        (
            "socket",
            "ImportError: module 'socket' is not available to hymes programs",
        ),
        (
            "open",
            "hymes_sdk.sandbox.SandboxError: hymes programs have no files",
        ),
        (
            "clock",
            "hymes_sdk.sandbox.SandboxError: hymes programs have no clock",
        ),
    ] {
        match init(&mut p, instruction).unwrap_err() {
            ProgramError::Refused { message, .. } => {
                assert!(message.starts_with(said), "{instruction}: {message}");
                assert!(message.contains("Traceback"), "{instruction}: {message}");
                assert!(
                    message.contains("app.py\", line"),
                    "{instruction}: {message}"
                );
            }
            other => panic!("{instruction}: expected the SDK's error, got {other:?}"),
        }
        then_serves(&mut p);
    }
    // What the SDK cannot cover: compiling text that is not Python makes CPython open a file to
    // quote the bad line. A trap, reported as the program's, and the next call is served.
    match init(&mut p, "syntax").unwrap_err() {
        ProgramError::Panic {
            function: "init", ..
        } => {}
        other => panic!("syntax: expected a trap, got {other:?}"),
    }
    then_serves(&mut p);
}

#[test]
fn print_and_logging_reach_the_hosts_log() {
    let Some(p) = load("hostile", relaxed()) else {
        return;
    };
    let mut p = p.unwrap();
    init(&mut p, "print").unwrap();
    let logs: Vec<String> = p
        .last_call()
        .logs
        .iter()
        .map(|l| format!("{:?} {}", l.level, l.message))
        .collect();
    assert!(
        logs.iter()
            .any(|l| l.ends_with("hello from a Python program")),
        "{logs:?}"
    );
    assert!(
        logs.iter()
            .any(|l| l.ends_with("a warning through logging") && l.contains("Warn")),
        "{logs:?}"
    );
}

#[test]
fn nan_and_inf_in_a_constraint_are_refused() {
    let Some(p) = load("hostile", relaxed()) else {
        return;
    };
    let mut p = p.unwrap();
    init(&mut p, "behave").unwrap();
    let obs = smoke::observation(1);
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
}

#[test]
fn random_and_hashing_are_the_same_in_every_instance() {
    let Some(a) = load("determinism", relaxed()) else {
        return;
    };
    let mut a = a.unwrap();
    let mut b = load("determinism", relaxed()).unwrap().unwrap();
    let obs = smoke::observation(1);
    let first = init(&mut a, "go").unwrap();
    assert_eq!(first, init(&mut b, "go").unwrap());
    let next_a = a.update(false, &obs).cloned().unwrap();
    let next_b = b.update(false, &obs).cloned().unwrap();
    assert_eq!(next_a, next_b);
    // random.random() moved on within the instance: the state is real, not a constant.
    assert_ne!(first.bindings[0], next_a.bindings[0]);
}

#[test]
fn the_python_sdks_declared_rules_split_by_source_as_the_rust_sdks() {
    // tests/fixtures-py/rules runs the Rust SDK's test of the split inside the sandbox: its
    // `init` refuses, naming the check, at the first that does not hold.
    let Some(p) = load("rules", relaxed()) else {
        return;
    };
    let mut p = p.unwrap();
    if let Err(e) = init(&mut p, "check") {
        panic!("{}", refused(&e));
    }
}

/// A run report without what names the program (its file and digest) or measures its cost
/// (fuel and memory): what is left is the row (CSR, TSR) and each episode as it went, with its
/// digest (the events and the active stage after each update).
fn rows(report: &Value) -> Value {
    match report {
        Value::Object(map) => Value::Object(
            map.iter()
                .filter(|(k, _)| {
                    !matches!(
                        k.as_str(),
                        "program" | "fuel_peak" | "memory_peak" | "episode_fuel"
                    )
                })
                .map(|(k, v)| (k.clone(), rows(v)))
                .collect(),
        ),
        Value::Array(items) => Value::Array(items.iter().map(rows).collect()),
        other => other.clone(),
    }
}

#[test]
fn the_counting_port_gives_the_rust_programs_episodes() {
    let Some(py) = program_path("counting") else {
        return;
    };
    let Some(py_0_3) = counting_on_0_3_0() else {
        return;
    };
    let dir = support::scratch("python", "counting");
    let rust = fixtures().path("counting");
    // Every task of the counting family: the pours (with and without a first object) and the
    // button whose count is on a card. Development seeds (EVALUATION.md rule 4). The Python
    // program on interface 0.4.0 (columns) and on 0.3.0 (records), the Rust one on 0.3.0. Then
    // the pour task with a first object judged by proprioception alone: what the program judges
    // there is its declared rules' proprio part (the holding rule's jaw tracked since it shut,
    // the let-go), which the default arm's episodes never read.
    let every = [("rust", &rust), ("python", &py), ("python-0.3.0", &py_0_3)];
    for (task, pace, programs) in [
        ("count-sauce-cookies-drainer", "all", &every[..]),
        ("count-butter-pour-drainer", "all", &every[..]),
        ("real-button-count", "all", &every[..]),
        ("count-butter-pour-drainer", "proprio-only", &every[..2]),
    ] {
        let mut reports = Vec::new();
        for (name, program) in programs {
            let report = dir.join(format!("{task}-{pace}-{name}.json"));
            let run = hymes(&[
                "run".as_ref(),
                "--task".as_ref(),
                task.as_ref(),
                "--program".as_ref(),
                program.as_os_str(),
                "--pace".as_ref(),
                pace.as_ref(),
                "--episodes".as_ref(),
                "3".as_ref(),
                "--seed".as_ref(),
                "20100".as_ref(),
                "--quiet".as_ref(),
                "--report".as_ref(),
                report.as_os_str(),
            ]);
            assert_eq!(
                run.code, 0,
                "{task} {pace} {name}: {}{}",
                run.stdout, run.stderr
            );
            reports.push(
                serde_json::from_str::<Value>(&std::fs::read_to_string(&report).unwrap()).unwrap(),
            );
        }
        let rust = rows(&reports[0]);
        assert_eq!(rust["outcomes"].as_array().map(Vec::len), Some(3), "{rust}");
        for (report, (name, _)) in reports.iter().zip(programs).skip(1) {
            assert_eq!(rust, rows(report), "{task}, --pace {pace}, {name}");
        }
    }
}

#[test]
fn the_counting_port_benches_as_the_rust_program_does() {
    let Some(py) = program_path("counting") else {
        return;
    };
    let dir = support::scratch("python", "bench");
    let rust = fixtures().path("counting");
    // `hymes bench --program`: the same table (the bench's protocol, rows, categories and the
    // real-robot table) from the Python port as from the Rust program, but for the program's
    // name and digest. Development seeds, both arms that run a program.
    let mut reports = Vec::new();
    for (name, program) in [("rust", &rust), ("python", &py)] {
        let report = dir.join(format!("bench-{name}.json"));
        let run = hymes(&[
            "bench".as_ref(),
            "--program".as_ref(),
            program.as_os_str(),
            "--tasks".as_ref(),
            "count-butter-pour-drainer,real-button-count".as_ref(),
            "--episodes".as_ref(),
            "2".as_ref(),
            "--seed".as_ref(),
            "20200".as_ref(),
            "--arms".as_ref(),
            "hymes,oracle".as_ref(),
            "--quiet".as_ref(),
            "--report".as_ref(),
            report.as_os_str(),
        ]);
        assert_eq!(run.code, 0, "bench {name}: {}{}", run.stdout, run.stderr);
        reports.push(
            serde_json::from_str::<Value>(&std::fs::read_to_string(&report).unwrap()).unwrap(),
        );
    }
    let names: Vec<_> = reports[1]["protocol"]["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["program"]["name"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(
        names,
        ["counting.wasm", "counting.wasm"],
        "the Python program ran"
    );
    assert_eq!(rows(&reports[0]), rows(&reports[1]));
    // A bare component names no tasks of its own, and the ablation needs drafts.
    let run = hymes(&["bench".as_ref(), "--program".as_ref(), py.as_os_str()]);
    assert_ne!(run.code, 0);
    assert!(run.stderr.contains("--tasks"), "{}", run.stderr);
    let run = hymes(&[
        "bench".as_ref(),
        "--ablation".as_ref(),
        "--program".as_ref(),
        py.as_os_str(),
    ]);
    assert_ne!(run.code, 0);
    assert!(run.stderr.contains("without --program"), "{}", run.stderr);
}

#[test]
fn validate_passes_a_python_program_deterministic_and_within_its_limits() {
    let Some(py) = program_path("counting") else {
        return;
    };
    let dir = support::scratch("python", "validate");
    let report = dir.join("validate.json");
    let run = hymes(&[
        "validate".as_ref(),
        py.as_os_str(),
        "--tasks".as_ref(),
        "real-button-count".as_ref(),
        "--episodes".as_ref(),
        "2".as_ref(),
        "--seed".as_ref(),
        "7".as_ref(),
        "--report".as_ref(),
        report.as_os_str(),
    ]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let report: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    for name in ["load", "limits", "determinism"] {
        let check = report["checks"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["name"] == name)
            .unwrap_or_else(|| panic!("no check {name} in {report}"));
        assert_eq!(check["status"], "pass", "{check}");
    }
}

#[test]
fn learn_keeps_a_fix_to_a_python_draft_with_its_lineage() {
    let Some(tool) = tool() else {
        return;
    };
    // The counting port with the Rust learn test's seeded bug: the rest radius at 0.20 m, so the
    // button task's plan ends with the arm still by the button.
    let root = workspace_root();
    let source = std::fs::read_to_string(root.join("plugins-py/counting/app.py")).unwrap();
    let draft_app = source.replacen("\nREST_RADIUS_M = 0.02\n", "\nREST_RADIUS_M = 0.20\n", 1);
    assert_ne!(
        draft_app, source,
        "plugins-py/counting sets REST_RADIUS_M = 0.02"
    );
    let base = support::scratch("python", "learn");
    let draft = base.join("learn-draft");
    std::fs::create_dir_all(&draft).unwrap();
    std::fs::write(draft.join("app.py"), draft_app).unwrap();
    let out = base.join("out");
    let fix = "test -s SDK.md && grep -q hymes_sdk SDK.md && grep -q 'a Python program' PROMPT.md \
               && sed -i 's/^REST_RADIUS_M = 0.20$/REST_RADIUS_M = 0.02/' app.py \
               && grep -q '^REST_RADIUS_M = 0.02$' app.py";
    let learn = |agent: &str| {
        hymes_env(
            &[
                "learn".as_ref(),
                "--program".as_ref(),
                draft.as_os_str(),
                "--task".as_ref(),
                "real-button-count".as_ref(),
                "--expert".as_ref(),
                "--episodes".as_ref(),
                "3".as_ref(),
                "--seed".as_ref(),
                "10000".as_ref(),
                "--eval-episodes".as_ref(),
                "1".as_ref(),
                "--agent".as_ref(),
                agent.as_ref(),
                "--rounds".as_ref(),
                "1".as_ref(),
                "--agent-timeout".as_ref(),
                "20".as_ref(),
                "--workers".as_ref(),
                "1".as_ref(),
                // A Python component carries its interpreter: compiling one in this debug build
                // passed the default 30 s bound with little to spare, and missed it on a loaded
                // machine. The bound is not what this test is about.
                "--compile-timeout".as_ref(),
                "300".as_ref(),
                "--out".as_ref(),
                out.as_os_str(),
            ],
            &[("HYMES_COMPONENTIZE_PY", tool.to_str().unwrap())],
        )
    };
    let run = learn(fix);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let tsr = |v: &Value| v["tsr"].as_f64().expect("a TSR");
    let round = &report["rounds"][0];
    let (initial, fixed) = (tsr(&report["initial"]), tsr(&round["candidate"]));
    assert!(
        initial < 0.5,
        "the seeded bug should fail most episodes: {initial}"
    );
    assert!(fixed >= initial + 0.05, "the fix: {initial} -> {fixed}");
    assert_eq!(round["kept"], true, "{report:#}");
    assert_eq!(
        round["changed"],
        serde_json::json!(["app.py"]),
        "{report:#}"
    );
    // The kept artifact: a Python program on 0.4.0, named after its folder, its parent round 0's.
    let run = hymes(&[
        "inspect".as_ref(),
        "--json".as_ref(),
        out.join("round-001/artifact.wasm").as_os_str(),
    ]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let kept: Value = serde_json::from_str(&run.stdout).unwrap();
    let manifest = &kept["manifest"];
    assert_eq!(manifest["name"], "learn-draft", "{kept:#}");
    assert_eq!(manifest["interface"], "0.4.0", "{kept:#}");
    let state: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("state.json")).unwrap()).unwrap();
    assert_eq!(manifest["parent"], state["initial"]["digest"], "{kept:#}");
    let lineage = manifest["lineage"].as_array().expect("lineage");
    assert_eq!(lineage.len(), 1, "{kept:#}");
    assert_eq!(lineage[0]["scores"]["round"], 1.0, "{kept:#}");
}
