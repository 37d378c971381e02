//! `hymes validate` and `hymes merge` as a CI job runs them: shards merged equal one machine, a
//! candidate that traps in one episode fails with that episode named, bad arguments exit 2, an
//! untrusted artifact fails `trust`, and the JUnit file is well-formed XML with one test case per
//! check. Few, short episodes (the counting program on `real-button-count`); needs ONNX Runtime
//! (scripts/setup-onnxruntime) for the committed arena policy.

#![allow(clippy::unwrap_used)]

mod support;

use std::path::{Path, PathBuf};

use hymes_tests::{fixtures, workspace_root};
use serde_json::Value;
use support::{hymes, hymes_env, keygen};

fn scratch(test: &str) -> PathBuf {
    support::scratch("validate", test)
}

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn check<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap_or_else(|| panic!("no check {name} in {report}"))
}

/// The reason `report`'s check `name` gives, which must have failed.
fn failed<'a>(report: &'a Value, name: &str) -> &'a str {
    let c = check(report, name);
    assert_eq!(c["status"], "fail", "{c}");
    c["reason"]
        .as_str()
        .unwrap_or_else(|| panic!("no reason in {c}"))
}

/// Seeds 7 and 8 fall in two lockstep blocks (batch 8), so two shards get one episode each.
fn counting_args(report: &Path) -> Vec<String> {
    vec![
        "validate".into(),
        s(&fixtures().path("counting")),
        "--tasks".into(),
        "real-button-count".into(),
        "--episodes".into(),
        "2".into(),
        "--seed".into(),
        "7".into(),
        "--report".into(),
        s(report),
    ]
}

#[test]
fn two_shards_merged_equal_one_machine() {
    let dir = scratch("shards");
    let whole = dir.join("whole.json");
    let run = hymes(&counting_args(&whole));
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);

    let mut parts = Vec::new();
    for i in 1..=2 {
        let part = dir.join(format!("shard{i}.json"));
        let mut args = counting_args(&part);
        args.extend(["--shard".into(), format!("{i}/2")]);
        let run = hymes(&args);
        assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
        let r = json(&part);
        assert_eq!(r["execution"]["shards"], serde_json::json!([i]));
        assert_eq!(r["outcomes"].as_array().unwrap().len(), 1, "shard {i}");
        parts.push(part);
    }
    let merged = dir.join("merged.json");
    let junit = dir.join("merged.xml");
    // Any order.
    let run = hymes(&[
        "merge".into(),
        s(&parts[1]),
        s(&parts[0]),
        "--report".into(),
        s(&merged),
        "--junit".into(),
        s(&junit),
    ]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);

    let (mut a, mut b) = (json(&whole), json(&merged));
    assert_eq!(b["execution"]["shards"], serde_json::json!([1, 2]));
    assert_eq!(b["execution"]["of"], 2);
    a.as_object_mut().unwrap().remove("execution");
    b.as_object_mut().unwrap().remove("execution");
    assert_eq!(a, b, "merged shards differ from one machine's report");
    assert_eq!(a["outcomes"].as_array().unwrap().len(), 2);
    assert_eq!(check(&a, "determinism")["status"], "pass");

    // A missing shard and a duplicate one are refused, naming the shard.
    let out = dir.join("bad.json");
    let run = hymes(&["merge".into(), s(&parts[0]), "--report".into(), s(&out)]);
    assert_eq!(run.code, 2, "{}", run.stdout);
    assert!(run.stderr.contains("2/2 missing"), "{}", run.stderr);
    let run = hymes(&[
        "merge".into(),
        s(&parts[0]),
        s(&parts[1]),
        s(&parts[0]),
        "--report".into(),
        s(&out),
    ]);
    assert_eq!(run.code, 2, "{}", run.stdout);
    assert!(
        run.stderr.contains("shard 1/2 appears twice"),
        "{}",
        run.stderr
    );
    // Shards of another validation (another seed) are not merged.
    let other = dir.join("other.json");
    let mut args = counting_args(&other);
    args[7] = "9".into();
    args.extend(["--shard".into(), "2/2".into()]);
    assert_eq!(hymes(&args).code, 0);
    let run = hymes(&[
        "merge".into(),
        s(&parts[0]),
        s(&other),
        "--report".into(),
        s(&out),
    ]);
    assert_eq!(run.code, 2, "{}", run.stdout);
    assert!(run.stderr.contains("settings differ"), "{}", run.stderr);

    well_formed_junit(&std::fs::read_to_string(&junit).unwrap(), &[]);
}

#[test]
fn a_candidate_that_traps_in_one_episode_fails_naming_it() {
    let dir = scratch("trap");
    let report = dir.join("report.json");
    let junit = dir.join("report.xml");
    // `midway` panics in select from arena step 40 in the episodes whose first keypoint lies at
    // an even millimetre, as perception reports it (bias and noise included): seed 5 of this task,
    // not seed 4.
    let run = hymes(&[
        "validate".into(),
        s(&fixtures().path("midway")),
        "--tasks".into(),
        "count-sauce-cookies-drainer".into(),
        "--episodes".into(),
        "2".into(),
        "--seed".into(),
        "4".into(),
        "--report".into(),
        s(&report),
        "--junit".into(),
        s(&junit),
    ]);
    assert_eq!(run.code, 1, "{}{}", run.stdout, run.stderr);
    let r = json(&report);
    assert_eq!(r["passed"], false);
    let reason = failed(&r, "limits");
    assert!(
        reason.contains("1 of 2 episodes")
            && reason.contains("count-sauce-cookies-drainer seed 5 (episode 1): panic")
            && reason.contains("midway through the episode"),
        "{reason}"
    );
    assert!(reason.contains("fuel peak"), "{reason}");
    assert_eq!(check(&r, "load")["status"], "pass");
    assert_eq!(check(&r, "trust")["status"], "skip");
    assert!(run.stdout.contains("FAIL limits"), "{}", run.stdout);
    well_formed_junit(&std::fs::read_to_string(&junit).unwrap(), &["limits"]);
}

#[test]
fn a_candidate_that_refuses_or_panics_at_init_fails_limits() {
    let dir = scratch("init");
    // `panic` panics in init; the transfer program refuses the button task's instruction.
    for (name, expected) in [
        (
            "panic",
            "real-button-count seed 0 (episode 0): panic at control step 0",
        ),
        (
            "transfer",
            "real-button-count seed 0 (episode 0): refused at control step 0",
        ),
    ] {
        let path = if name == "transfer" {
            fixtures()
                .path("counting")
                .with_file_name("hymes_plugin_transfer.wasm")
        } else {
            fixtures().path(name)
        };
        let report = dir.join(format!("{name}.json"));
        let run = hymes(&[
            "validate".into(),
            s(&path),
            "--tasks".into(),
            "real-button-count".into(),
            "--episodes".into(),
            "1".into(),
            "--report".into(),
            s(&report),
        ]);
        assert_eq!(run.code, 1, "{name}: {}{}", run.stdout, run.stderr);
        let r = json(&report);
        assert_eq!(r["outcomes"].as_array().unwrap().len(), 1, "{name}");
        let reason = failed(&r, "limits");
        assert!(reason.contains(expected), "{name}: {reason}");
    }
}

/// `hymes validate` of `program` on the button task, 2 episodes from seed 8, the scripted expert
/// moving the arm, its report to `report`, with `extra` arguments.
fn on_the_button(program: &Path, extra: &[&str], report: &Path) -> support::Run {
    let mut args: Vec<String> = vec![
        "validate".into(),
        s(program),
        "--tasks".into(),
        "real-button-count".into(),
        "--episodes".into(),
        "2".into(),
        "--seed".into(),
        "8".into(),
        "--expert".into(),
        "--report".into(),
        s(report),
    ];
    args.extend(extra.iter().map(|a| a.to_string()));
    hymes(&args)
}

#[test]
fn scores_and_the_reference_are_checked_against_their_thresholds() {
    let dir = scratch("scores");
    let (counting, midway) = (fixtures().path("counting"), fixtures().path("midway"));
    // The scripted expert moves the arm: the counting program then presses the count (TSR 1);
    // midway panics mid-episode at seeds 8 and 9 (its doomed seeds under perception's bias and
    // noise), so
    // the arm holds short of the goal (TSR 0).
    let report = dir.join("good.json");
    let c = s(&counting);
    let run = on_the_button(
        &counting,
        &["--min-tsr", "1", "--min-csr", "1", "--reference", &c],
        &report,
    );
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let r = json(&report);
    assert_eq!(check(&r, "scores")["status"], "pass");
    assert_eq!(check(&r, "reference")["status"], "pass");

    let report = dir.join("worse.json");
    let run = on_the_button(
        &midway,
        &[
            "--min-tsr",
            "0.5",
            "--reference",
            &c,
            "--max-regression",
            "0.5",
        ],
        &report,
    );
    assert_eq!(run.code, 1, "{}{}", run.stdout, run.stderr);
    let r = json(&report);
    let scores = failed(&r, "scores");
    assert!(scores.contains("TSR 0.000 (min 0.500)"), "{scores}");
    let reference = failed(&r, "reference");
    assert!(
        reference.contains("regression 1.000 (max 0.500)"),
        "{reference}"
    );
}

/// `--min-gain` (what `hymes learn` asks of a candidate): a gain over the reference, not only no
/// regression; `--trace` records the candidate's episodes for `hymes replay`.
#[test]
fn a_min_gain_asks_the_candidate_to_beat_the_reference_and_trace_records_it() {
    let dir = scratch("gain");
    let (counting, midway) = (fixtures().path("counting"), fixtures().path("midway"));
    let validate = |program: &Path, reference: &Path, name: &str| {
        let report = dir.join(format!("{name}.json"));
        let trace = dir.join(format!("{name}.mcap"));
        let (reference, trace_arg) = (s(reference), s(&trace));
        let run = on_the_button(
            program,
            &[
                "--reference",
                &reference,
                "--min-gain",
                "0.25",
                "--trace",
                &trace_arg,
            ],
            &report,
        );
        (run, json(&report), trace)
    };
    // Counting (TSR 1) against midway (TSR 0 at seeds 8 and 9): a gain of 1.
    let (run, r, trace) = validate(&counting, &midway, "better");
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let reference = check(&r, "reference");
    assert!(
        reference["reason"]
            .as_str()
            .unwrap()
            .contains("gain 1.000 (min 0.250)"),
        "{reference}"
    );
    assert_eq!(r["settings"]["min_gain"], 0.25);
    let replay = hymes(&["replay".into(), s(&trace), "--program".into(), s(&counting)]);
    assert_eq!(replay.code, 0, "{}{}", replay.stdout, replay.stderr);
    assert!(
        replay
            .stdout
            .contains("2 of 2 episodes replay the same transitions"),
        "{}",
        replay.stdout
    );
    // Against itself: no regression, but no gain either.
    let (run, r, _) = validate(&counting, &counting, "same");
    assert_eq!(run.code, 1, "{}{}", run.stdout, run.stderr);
    let reference = failed(&r, "reference");
    assert!(
        reference.contains("TSR 1.000 is not at least the reference's 1.000 + min gain 0.250"),
        "{reference}"
    );
}

#[test]
fn bad_arguments_exit_2() {
    let dir = scratch("args");
    let report = dir.join("r.json");
    let counting = s(&fixtures().path("counting"));
    let cases: Vec<Vec<String>> = vec![
        // No such file.
        vec![
            "validate".into(),
            s(&dir.join("missing.wasm")),
            "--tasks".into(),
            "real-button-count".into(),
            "--report".into(),
            s(&report),
        ],
        // No such task.
        vec![
            "validate".into(),
            counting.clone(),
            "--tasks".into(),
            "no-such-task".into(),
            "--report".into(),
            s(&report),
        ],
        // Shards are 1-based.
        vec![
            "validate".into(),
            counting.clone(),
            "--shard".into(),
            "0/2".into(),
            "--report".into(),
            s(&report),
        ],
        vec![
            "validate".into(),
            counting.clone(),
            "--shard".into(),
            "3/2".into(),
            "--report".into(),
            s(&report),
        ],
        // --max-regression needs --reference; a rate is 0..1; --report is required.
        vec![
            "validate".into(),
            counting.clone(),
            "--max-regression".into(),
            "0.1".into(),
            "--report".into(),
            s(&report),
        ],
        vec![
            "validate".into(),
            counting.clone(),
            "--min-tsr".into(),
            "2".into(),
            "--report".into(),
            s(&report),
        ],
        vec!["validate".into(), counting.clone()],
        // An unreadable reference.
        vec![
            "validate".into(),
            counting,
            "--tasks".into(),
            "real-button-count".into(),
            "--reference".into(),
            s(&dir.join("missing.wasm")),
            "--report".into(),
            s(&report),
        ],
        // Merge: an unreadable report, a file that is not one.
        vec![
            "merge".into(),
            s(&dir.join("missing.json")),
            "--report".into(),
            s(&report),
        ],
        vec![
            "merge".into(),
            s(&fixtures().path("counting")),
            "--report".into(),
            s(&report),
        ],
    ];
    for args in cases {
        let run = hymes(&args);
        assert_eq!(run.code, 2, "{args:?}: {}{}", run.stdout, run.stderr);
        assert!(!run.stderr.trim().is_empty(), "{args:?}: no reason given");
    }
    assert!(
        !report.exists(),
        "no report from a command that could not run"
    );
}

#[test]
fn trust_admits_a_signed_artifact_and_refuses_an_untrusted_one() {
    let dir = scratch("trust");
    let artifact = dir.join("a.wasm");
    let manifest = workspace_root().join("host/artifact/m.example.toml");
    let run = hymes(&[
        "pack".into(),
        s(&fixtures().path("counting")),
        "--manifest".into(),
        s(&manifest),
        "-o".into(),
        s(&artifact),
    ]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let (key, public) = keygen(&dir.join("ours"));
    let (_, foreign) = keygen(&dir.join("theirs"));
    let signed = dir.join("signed.wasm");
    let run = hymes(&[
        "sign".into(),
        s(&artifact),
        "--key".into(),
        s(&key),
        "-o".into(),
        s(&signed),
    ]);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    let trusted = dir.join("trusted");
    let untrusted = dir.join("untrusted");
    for (folder, key) in [(&trusted, &public), (&untrusted, &foreign)] {
        std::fs::create_dir_all(folder).unwrap();
        std::fs::copy(key, folder.join(key.file_name().unwrap())).unwrap();
    }
    let validate = |program: &Path, trust: &Path, report: &Path| {
        hymes(&[
            "validate".into(),
            s(program),
            "--tasks".into(),
            "real-button-count".into(),
            "--episodes".into(),
            "1".into(),
            "--trust".into(),
            s(trust),
            "--report".into(),
            s(report),
        ])
    };

    let report = dir.join("ok.json");
    let run = validate(&signed, &trusted, &report);
    assert_eq!(run.code, 0, "{}{}", run.stdout, run.stderr);
    assert_eq!(check(&json(&report), "trust")["status"], "pass");

    let report = dir.join("untrusted.json");
    let run = validate(&signed, &untrusted, &report);
    assert_eq!(run.code, 1, "{}{}", run.stdout, run.stderr);
    let r = json(&report);
    let trust = failed(&r, "trust");
    assert!(trust.contains("untrusted"), "{trust}");
    // Refused before it is instantiated: nothing ran.
    assert_eq!(check(&r, "load")["status"], "skip");
    assert!(r["outcomes"].as_array().unwrap().is_empty());

    let report = dir.join("unsigned.json");
    let run = validate(&artifact, &trusted, &report);
    assert_eq!(run.code, 1, "{}{}", run.stdout, run.stderr);
    let r = json(&report);
    assert!(
        check(&r, "trust")["reason"]
            .as_str()
            .unwrap()
            .contains("unsigned"),
        "{r}"
    );
}

/// A small XML well-formedness check (tags nest and close, attributes are quoted, text holds no
/// raw `<` or stray `&`), then JUnit's shape: `testsuites` > `testsuite` > one `testcase` per
/// check, a `failure` in exactly the `failing` ones.
fn well_formed_junit(xml: &str, failing: &[&str]) {
    let body = xml
        .strip_prefix("<?xml version=\"1.0\" encoding=\"UTF-8\"?>")
        .unwrap_or_else(|| panic!("no XML declaration: {xml}"));
    let mut stack: Vec<String> = Vec::new();
    let mut cases: Vec<(String, Vec<String>)> = Vec::new();
    let mut rest = body;
    let check_text = |t: &str| {
        let mut t = t;
        while let Some(i) = t.find('&') {
            let after = &t[i + 1..];
            assert!(
                ["amp;", "lt;", "gt;", "quot;", "apos;"]
                    .iter()
                    .any(|e| after.starts_with(e)),
                "stray & in {xml}"
            );
            t = after;
        }
    };
    while let Some(open) = rest.find('<') {
        check_text(&rest[..open]);
        let close = rest[open..].find('>').unwrap() + open;
        let tag = &rest[open + 1..close];
        assert!(!tag.contains('<'), "unclosed tag in {xml}");
        if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(stack.pop().as_deref(), Some(name), "mismatched </{name}>");
        } else {
            let self_closing = tag.ends_with('/');
            let tag = tag.trim_end_matches('/');
            let (name, attrs) = tag.split_once(' ').unwrap_or((tag, ""));
            // Attributes: name="value" pairs, values without a raw quote or <.
            let mut a = attrs.trim();
            let mut parsed = Vec::new();
            while !a.is_empty() {
                let (key, after) = a.split_once("=\"").expect("attribute name=\"value\"");
                let end = after.find('"').expect("closing quote");
                check_text(&after[..end]);
                parsed.push((key.trim().to_string(), after[..end].to_string()));
                a = after[end + 1..].trim_start();
            }
            let parent = stack.last().map(String::as_str);
            match name {
                "testsuites" => assert_eq!(parent, None),
                "testsuite" => assert_eq!(parent, Some("testsuites")),
                "testcase" => {
                    assert_eq!(parent, Some("testsuite"));
                    let n = parsed.iter().find(|(k, _)| k == "name").unwrap();
                    cases.push((n.1.clone(), Vec::new()));
                }
                "failure" | "skipped" | "system-out" => {
                    assert_eq!(parent, Some("testcase"));
                    cases.last_mut().unwrap().1.push(name.to_string());
                }
                other => panic!("unexpected element {other}"),
            }
            if !self_closing {
                stack.push(name.to_string());
            }
        }
        rest = &rest[close + 1..];
    }
    check_text(rest);
    assert!(stack.is_empty(), "unclosed {stack:?}");
    let names: Vec<&str> = cases.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "load",
            "trust",
            "limits",
            "determinism",
            "scores",
            "reference"
        ]
    );
    for (name, children) in &cases {
        assert_eq!(
            children.contains(&"failure".to_string()),
            failing.contains(&name.as_str()),
            "{name}: {children:?}"
        );
    }
}

/// Validates `candidate` on one task with `flags`; asserts it exits 1 with `load` failed and no
/// episodes run, and returns the `load` reason.
fn load_fails(name: &str, candidate: &Path, flags: &[&str]) -> String {
    let report = scratch(name).join("r.json");
    let mut args = vec![
        "validate".into(),
        s(candidate),
        "--tasks".into(),
        "real-button-count".into(),
    ];
    args.extend(flags.iter().map(|f| f.to_string()));
    args.extend(["--report".into(), s(&report)]);
    // Without the code cache: a hit would compile nothing, leaving the bounds nothing to bound.
    let run = hymes_env(&args, &[("HYMES_NO_CACHE", "1")]);
    assert_eq!(run.code, 1, "{}{}", run.stdout, run.stderr);
    let r = json(&report);
    let reason = failed(&r, "load").to_string();
    assert!(r["outcomes"].as_array().unwrap().is_empty());
    reason
}

/// `hymes validate` refuses `flag value` before doing anything, saying `why`.
fn refuses(flag: &str, value: &str, why: &str) {
    let report = scratch("refused").join("r.json");
    let bad = hymes(&[
        "validate".into(),
        s(&fixtures().path("counting")),
        flag.into(),
        value.into(),
        "--report".into(),
        s(&report),
    ]);
    assert_eq!(bad.code, 2, "{}", bad.stderr);
    assert!(bad.stderr.contains(why), "{}", bad.stderr);
}

#[test]
fn a_candidate_that_is_no_component_fails_load_in_the_compiling_child() {
    let dir = scratch("garbage");
    let candidate = dir.join("garbage.wasm");
    // A WebAssembly header, then bytes that are nothing.
    let mut bytes = b"\0asm\x0d\0\x01\0".to_vec();
    bytes.extend((0..4096u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8));
    std::fs::write(&candidate, bytes).unwrap();
    let reason = load_fails("garbage-run", &candidate, &[]);
    assert!(reason.starts_with("malformed component"), "{reason}");
}

#[test]
fn compiling_past_the_bound_kills_the_child_and_fails_load() {
    // No compile (nor process start) finishes in a millisecond.
    let reason = load_fails(
        "compile-bound",
        &fixtures().path("counting"),
        &["--compile-timeout", "0.001"],
    );
    assert!(
        reason
            .contains("compiling took longer than 1ms (the child process compiling it was killed)"),
        "{reason}"
    );
    refuses("--compile-timeout", "0", "not a positive number of seconds");
}

#[test]
fn compiling_past_the_memory_bound_fails_load() {
    // A typical program needs under 32 MiB to compile; 8 is not enough for any.
    let reason = load_fails(
        "compile-memory",
        &fixtures().path("counting"),
        &["--compile-memory", "8"],
    );
    assert!(
        reason.contains("compiling needed more than the 8 MiB memory bound"),
        "{reason}"
    );
    refuses(
        "--compile-memory",
        "0",
        "not a positive whole number of MiB",
    );
}
