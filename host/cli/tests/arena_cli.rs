//! The arena's commands end to end: `hymes tasks --json`, `hymes expert --report`, `hymes demos`.

use std::{path::PathBuf, process::Command};

/// A fresh folder for one test under cargo's per-target scratch directory.
fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("arena_cli")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch folder");
    dir
}

fn hymes(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_hymes"))
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

#[test]
fn tasks_json_lists_fifteen_tasks_in_five_categories() {
    let (code, stdout) = hymes(&["tasks", "--json"]);
    assert_eq!(code, 0);
    let tasks: serde_json::Value = serde_json::from_str(&stdout).expect("JSON");
    let tasks = tasks.as_array().expect("an array");
    assert_eq!(tasks.len(), 15);
    let mut categories: Vec<&str> = tasks
        .iter()
        .filter_map(|t| t["category"].as_str())
        .collect();
    categories.sort_unstable();
    categories.dedup();
    assert_eq!(
        categories,
        ["counting", "occlusion", "real", "sequence", "transferring"]
    );
    for t in tasks {
        assert!(
            t["id"].is_string() && t["episodes"].is_u64() && t["instruction"].is_string(),
            "{t}"
        );
    }
}

#[test]
fn expert_report_has_a_row_per_task_with_fractions() {
    let dir = scratch("expert");
    let report = dir.join("report.json");
    let path = report.to_str().expect("utf-8 path");
    let (code, stdout) = hymes(&["expert", "--task", "real-observe-pick", "--report", path]);
    assert_eq!(code, 0, "{stdout}");
    let text = std::fs::read_to_string(&report).expect("written");
    let json: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    let row = &json["rows"][0];
    assert_eq!(row["task"], "real-observe-pick");
    assert_eq!(row["category"], "real");
    assert_eq!(row["episodes"], 10);
    assert!(
        row["tsr"]
            .as_f64()
            .is_some_and(|v| (0.95..=1.0).contains(&v)),
        "{row}"
    );
    assert!(
        row["csr"]
            .as_f64()
            .is_some_and(|v| (0.0..=1.0).contains(&v)),
        "{row}"
    );
    let (code, _) = hymes(&["expert", "--task", "no-such-task"]);
    assert_eq!(code, 2);
}

#[test]
fn demos_are_written_and_read_back() {
    let dir = scratch("demos");
    let out = dir.to_str().expect("utf-8 path");
    let (code, stdout) = hymes(&[
        "demos",
        "--out",
        out,
        "--task",
        "real-button-count",
        "--episodes",
        "2",
    ]);
    assert_eq!(code, 0, "{stdout}");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("listed")
        .filter_map(Result::ok)
        .map(|e| e.path())
        .collect();
    files.sort();
    assert_eq!(files.len(), 2);
    for f in files {
        let reader = hymes_arena::demo::DemoReader::open(&f).expect("opens");
        assert!(
            reader.header().stages.len() <= 2,
            "demos press at most twice"
        );
        assert!(reader.count() > 10);
    }
}

#[test]
fn demos_of_a_transfer_with_other_objects() {
    let dir = scratch("demos-objects");
    let out = dir.to_str().expect("utf-8 path");
    let task = "transfer-butter-cheese-plate";
    let args = [
        "demos",
        "--out",
        out,
        "--task",
        task,
        "--episodes",
        "1",
        "--objects",
        "butter",
    ];
    let (code, stdout) = hymes(&args);
    assert_eq!(code, 0, "{stdout}");
    let file = dir.join("transfer-butter-cheese-plate-1obj-1000000.jsonl");
    let reader = hymes_arena::demo::DemoReader::open(&file).expect("opens");
    // Pick and place one object: two stages.
    assert_eq!(reader.header().stages.len(), 2);

    let (code, _) = hymes(&[
        "demos",
        "--out",
        out,
        "--task",
        task,
        "--objects",
        "cheddar",
    ]);
    assert_eq!(code, 2, "an unknown object cannot run");
    let pour = "count-sauce-cookies-drainer";
    let (code, _) = hymes(&["demos", "--out", out, "--task", pour, "--objects", "butter"]);
    assert_eq!(
        code, 2,
        "--objects on a task that is not a transfer cannot run"
    );
}

#[test]
fn demos_from_a_first_seed_and_never_below_the_demonstration_seeds() {
    let dir = scratch("demos-first-seed");
    let out = dir.to_str().expect("utf-8 path");
    let task = "count-sauce-cookies-drainer";
    let (code, stdout) = hymes(&[
        "demos",
        "--out",
        out,
        "--task",
        task,
        "--episodes",
        "1",
        "--first-seed",
        "1100000",
    ]);
    assert_eq!(code, 0, "{stdout}");
    let file = dir.join(format!("{task}-1100000.jsonl"));
    let reader = hymes_arena::demo::DemoReader::open(&file).expect("opens");
    assert_eq!(reader.header().seed, 1_100_000);
    for seed in ["0", "10000", "999999"] {
        let (code, _) = hymes(&[
            "demos",
            "--out",
            out,
            "--task",
            task,
            "--episodes",
            "1",
            "--first-seed",
            seed,
        ]);
        assert_ne!(
            code, 0,
            "--first-seed {seed} overlaps the evaluation or development seeds"
        );
    }
    assert!(!dir.join(format!("{task}-0.jsonl")).exists());
}
