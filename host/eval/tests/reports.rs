//! What users read, as golden snapshots (`tests/snapshots/`): a validation report's JSON, its
//! JUnit XML, the bench's table and the ablation's rows; and shard merging through the public API.
//! The inputs are fixed episodes (no loop run, no timing, no path), so the snapshots are
//! deterministic. After an intended change, bless them with
//! `HYMES_BLESS=1 cargo test -p hymes-eval --test reports` and review the diff.

#![allow(clippy::unwrap_used)]

use std::path::Path;

use hymes_arena::{Task, registry};
use hymes_eval::bench_table::{self, AblationRow, BenchReport};
use hymes_eval::{
    Check, Execution, MergeError, Report, ReportInputs, Rerun, Settings, Status, assemble,
    junit_xml, merge, merge_labelled,
};
use hymes_loop::record::{EpisodeOutcome, Failure, Identity, Mode};
use hymes_loop::{Actor, Arm, LoopConfig, Protocol, TaskProtocol};

fn identity(name: &str, digest: &str) -> Identity {
    Identity {
        name: name.into(),
        digest: digest.into(),
    }
}

fn outcome(index: u32, task: &Task, seed: u64, tsr: f64, failure: bool) -> EpisodeOutcome {
    EpisodeOutcome {
        index,
        task: task.id.clone(),
        category: task.category.as_str().into(),
        seed,
        mode: Mode::Hymes,
        csr: if tsr > 0.0 { 1.0 } else { 0.5 },
        tsr,
        stages: vec![("reach".into(), true), ("press".into(), tsr > 0.0)],
        memory_stage: None,
        control_steps: 40 + index,
        arena_steps: 160 + 4 * index,
        ended: if failure { "failure" } else { "goal" }.into(),
        failure: failure.then(|| Failure {
            control_step: 12,
            kind: "trap".into(),
            message: "wasm trap: unreachable <in select> & \"more\"".into(),
        }),
        transitions: vec![(10, "reach".into())],
        fuel_peak: 120_000 + u64::from(index),
        episode_fuel: 4_000_000,
        memory_peak: 65_536,
        held_chunks: 0,
        clamped_chunks: 1,
        digest: format!("{:064x}", u64::from(index) + 7),
    }
}

/// Two tasks, two episodes each (seeds 7 and 8: two lockstep blocks), one trap, a reference.
fn inputs() -> ReportInputs {
    let tasks: Vec<Task> = registry().into_iter().take(2).collect();
    let program = identity("candidate.wasm", "aa");
    let policy = identity("arena-policy", "bb");
    let mut outcomes = Vec::new();
    let mut reference = Vec::new();
    for (k, t) in tasks.iter().enumerate() {
        for e in 0..2u32 {
            let index = 2 * k as u32 + e;
            let seed = 7 + u64::from(e);
            outcomes.push(outcome(index, t, seed, f64::from(e), index == 3));
            reference.push(outcome(index, t, seed, 1.0, false));
        }
    }
    let determinism = [0u32, 2]
        .iter()
        .map(|&i| Rerun {
            index: i,
            task: outcomes[i as usize].task.clone(),
            seed: 7,
            digest: outcomes[i as usize].digest.clone(),
            rerun_digest: outcomes[i as usize].digest.clone(),
        })
        .collect();
    let per_task = tasks
        .iter()
        .map(|t| TaskProtocol {
            id: t.id.clone(),
            category: t.category.as_str().into(),
            episodes: 2,
            seeds: [7, 8],
            step_limit: t.step_limit,
            policy: policy.clone(),
            program: Some(program.clone()),
        })
        .collect();
    ReportInputs {
        program,
        reference: Some(identity("current.wasm", "cc")),
        policy,
        settings: Settings {
            tasks: tasks.iter().map(|t| t.id.clone()).collect(),
            episodes: Some(2),
            seed: 7,
            jobs: 4,
            batch: 8,
            actor: "policy".into(),
            trust_policy: false,
            min_tsr: 0.5,
            min_csr: 0.0,
            max_regression: Some(0.1),
            min_gain: 0.0,
            protocol: Protocol::new(&LoopConfig::default(), Actor::Policy, per_task),
        },
        load: Check::new(
            "load",
            Status::Pass,
            "loads; implements hymes:program@0.3.0",
        ),
        trust: Check::new(
            "trust",
            Status::Skip,
            "no --trust: the artifact's signatures were not checked",
        ),
        outcomes,
        reference_outcomes: reference,
        determinism,
        execution: Execution {
            shards: vec![1],
            of: 1,
            seconds: 0.0,
        },
    }
}

/// The inputs of shard `index` of 2: the block of seed 7 of each task to shard 1, of seed 8 to 2
/// (batch 1 would split them so; the merge only needs each episode once).
fn shard(index: u32) -> Report {
    let mut p = inputs();
    let keep = |o: &EpisodeOutcome| (o.seed == 7) == (index == 1);
    p.outcomes.retain(keep);
    p.reference_outcomes.retain(keep);
    p.determinism.retain(|r| (r.seed == 7) == (index == 1));
    p.execution = Execution {
        shards: vec![index],
        of: 2,
        seconds: 1.5,
    };
    assemble(p)
}

fn golden(file: &str, actual: &str) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/snapshots")
        .join(file);
    if std::env::var_os("HYMES_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, actual).unwrap();
    }
    let expected = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        actual == expected,
        "{file} changed; if intended, bless it with HYMES_BLESS=1 and review the diff:\n{actual}"
    );
}

#[test]
fn the_report_json_is_as_blessed() {
    let report = assemble(inputs());
    // The checks a user reads first: the trap fails `limits`, the scores miss the minimum, the
    // reference's TSR is higher by more than allowed.
    let status = |name: &str| report.check(name).unwrap().status;
    assert_eq!(status("limits"), Status::Fail);
    assert_eq!(status("determinism"), Status::Pass);
    assert_eq!(status("scores"), Status::Pass, "TSR 0.5 meets min 0.5");
    assert_eq!(
        status("reference"),
        Status::Fail,
        "0.5 below 1.0 by more than 0.1"
    );
    assert!(!report.passed);
    golden("report.json", &report.to_json());
    // It reads back as itself.
    assert_eq!(Report::from_json(&report.to_json()).unwrap(), report);
}

#[test]
fn the_junit_xml_is_as_blessed() {
    let xml = junit_xml(&assemble(inputs()));
    assert!(
        xml.contains("&lt;in select&gt; &amp; &quot;more&quot;"),
        "{xml}"
    );
    assert!(!xml.contains("<in select>"));
    golden("report.junit.xml", &xml);
}

#[test]
fn the_bench_table_layout_is_as_blessed() {
    let tasks = registry();
    let real = tasks
        .iter()
        .find(|t| t.category == hymes_arena::Category::Real)
        .unwrap();
    let chosen: Vec<Task> = tasks.iter().take(3).chain([real]).cloned().collect();
    let runs: Vec<(Arm, Vec<EpisodeOutcome>)> = [(Arm::Baseline, 0.0), (Arm::Hymes, 0.5)]
        .into_iter()
        .chain([(Arm::Oracle, 1.0)])
        .map(|(arm, tsr)| {
            let outcomes = chosen
                .iter()
                .enumerate()
                .flat_map(|(k, t)| {
                    (0..2).map(move |e| {
                        outcome(2 * k as u32 + e, t, u64::from(e), tsr * f64::from(e), false)
                    })
                })
                .collect();
            (arm, outcomes)
        })
        .collect();
    let table = bench_table::table(&chosen, &runs);
    golden("bench.txt", &bench_table::render(&table));
    let protocol = Protocol::new(&LoopConfig::default(), Actor::Policy, vec![]).with_arms(&[
        Arm::Baseline,
        Arm::Hymes,
        Arm::Oracle,
    ]);
    let json = serde_json::to_string_pretty(&BenchReport {
        protocol: &protocol,
        table: &table,
    })
    .unwrap();
    golden("bench.json", &(json + "\n"));
    let rows: Vec<AblationRow> = [("one-shot P(0)", 0.25), ("full", 0.75)]
        .into_iter()
        .map(|(variant, tsr)| AblationRow {
            variant: variant.into(),
            arm: Arm::Hymes,
            program: "refined".into(),
            sources: Some("all".into()),
            episodes: 12,
            csr: tsr,
            tsr,
            tsr_95: bench_table::wilson_95(12.0 * tsr, 12),
        })
        .collect();
    golden("ablation.txt", &bench_table::render_ablation(&rows));
}

#[test]
fn merged_shards_equal_the_one_machine_report_but_for_execution() {
    let whole = assemble(inputs());
    // Any order.
    let merged = merge(&[shard(2), shard(1)]).unwrap();
    assert_eq!(merged.execution.shards, vec![1, 2]);
    assert_eq!(merged.execution.of, 2);
    assert_eq!(merged.execution.seconds, 3.0);
    let strip = |mut r: Report| {
        r.execution = Execution {
            shards: vec![],
            of: 0,
            seconds: 0.0,
        };
        r
    };
    assert_eq!(strip(merged), strip(whole));
}

#[test]
fn shards_that_do_not_make_one_validation_are_refused_naming_them() {
    assert_eq!(merge(&[]).unwrap_err(), MergeError::Empty);
    let e = merge_labelled(&[("a.json", shard(1))]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "incomplete: shard(s) 2/2 missing from the reports"
    );
    let e = merge_labelled(&[
        ("a.json", shard(1)),
        ("b.json", shard(2)),
        ("c.json", shard(1)),
    ])
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "shard 1/2 appears twice: in a.json and c.json"
    );
    let mut other = shard(2);
    other.settings.seed = 9;
    let e = merge_labelled(&[("a.json", shard(1)), ("b.json", other)]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "a.json and b.json are not shards of one validation: their settings differ"
    );
    let mut other = shard(2);
    other.program.digest = "dd".into();
    let e = merge(&[shard(1), other]).unwrap_err();
    assert!(e.to_string().contains("their program differ"), "{e}");
}

#[test]
fn a_failed_load_or_trust_in_any_shard_stands_in_the_merge() {
    let mut bad = shard(2);
    bad.load = Check::new("load", Status::Fail, "malformed component");
    let merged = merge(&[shard(1), bad]).unwrap();
    assert_eq!(merged.check("load").unwrap().status, Status::Fail);
    assert!(!merged.passed);
    // Not loaded: the episode checks are skipped, not passed.
    assert_eq!(merged.check("limits").unwrap().status, Status::Skip);
}
