//! `hymes validate` on a real Slurm cluster, as the README runs it: the shards as a job array
//! (`sbatch --array=1-N`), `hymes merge` as a job that depends on the array
//! (`--dependency=afterany:<array id>`), and the merged report equal to one machine's in
//! everything but `execution`. Two validations at once: a passing candidate in 3 shards, and one
//! that panics in one episode in 2 shards (that shard's task fails with exit 1; the merge still
//! runs and its verdict is one machine's: failed, naming the episode).
//!
//! The cluster is Debian's slurm-wlm on this machine: `scripts/slurm-local` installs it with
//! apt-get when missing and starts slurmctld, slurmd and munge with their state in a folder of
//! this test process (stopped when the test ends, and by a watchdog when the process dies). The
//! test skips, printing why, when Slurm cannot be installed or run here (not root, no apt-get,
//! apt-get failed) or with `HYMES_SLURM=0`; a cluster that installs but does not come up, a job
//! that fails or a merge that differs fails it, with the jobs' states and output and the
//! daemons' logs. Needs ONNX Runtime (scripts/setup-onnxruntime) for the committed arena policy.

#![allow(clippy::unwrap_used)]

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use hymes_tests::{fixtures, workspace_root};
use serde_json::Value;
use support::{code_cache, hymes, service_from_script};

/// The README's job script ("Validating candidates in CI"), `{validate}` standing for its
/// `cand.wasm --tasks all`.
const VALIDATE_SBATCH: &str = "#!/bin/bash
#SBATCH --output=shards/%a.out
hymes validate {validate} --shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT --report shards/$SLURM_ARRAY_TASK_ID.json
";

/// The README's submission, `{n}` standing for its 8 shards.
const SUBMIT: &str = r#"mkdir -p shards
jid=$(sbatch --parsable --export=ALL --array=1-{n} validate.sbatch)
sbatch --export=ALL --dependency=afterany:$jid --output=merge.out --wrap "hymes merge shards/*.json --report report.json --junit report.xml"
"#;

/// How long the jobs may take in all, on a loaded two-core machine (a bound, not a figure).
const JOBS_TIMEOUT: Duration = Duration::from_secs(20 * 60);

/// Slurm job states that are final.
const FINAL: &[&str] = &[
    "COMPLETED",
    "FAILED",
    "CANCELLED",
    "TIMEOUT",
    "NODE_FAIL",
    "OUT_OF_MEMORY",
    "PREEMPTED",
    "BOOT_FAIL",
    "DEADLINE",
];

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

fn json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// A single-node cluster of this test process, stopped when dropped (also on a panic).
struct Cluster {
    dir: PathBuf,
    conf: String,
}

impl Cluster {
    /// The cluster, or `None` (with the reason printed) when Slurm cannot run on this machine.
    fn start() -> Option<Cluster> {
        if std::env::var("HYMES_SLURM").as_deref() == Ok("0") {
            println!("slurm test skipped (HYMES_SLURM=0)");
            return None;
        }
        // Short: munge's socket lives in it, and a socket path holds at most 107 bytes.
        let dir = std::env::temp_dir().join(format!("hymes-slurm-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let pid = std::process::id().to_string();
        let last = service_from_script(
            "slurm-local",
            &["start", "--dir", &s(&dir), "--parent", &pid],
            "slurm test",
        )?;
        let conf = last
            .strip_prefix("SLURM_CONF=")
            .unwrap_or_else(|| panic!("scripts/slurm-local printed no SLURM_CONF line: {last}"))
            .to_string();
        Some(Cluster { dir, conf })
    }

    /// A Slurm client command against this cluster, in `cwd`, with `bin` first on PATH.
    fn command(&self, program: &str, cwd: &Path, bin: &Path) -> Command {
        let path = std::env::var_os("PATH").unwrap_or_default();
        let mut dirs = vec![bin.to_path_buf()];
        dirs.extend(std::env::split_paths(&path));
        let mut cmd = Command::new(program);
        cmd.current_dir(cwd)
            .env("SLURM_CONF", &self.conf)
            .env("PATH", std::env::join_paths(dirs).unwrap())
            // What the jobs' `hymes` runs share with the other command-line tests.
            .env("CARGO_TARGET_DIR", workspace_root().join("target/fixtures"))
            .env("HYMES_CACHE_DIR", code_cache());
        cmd
    }

    /// `scontrol show job -o ID`: one map of fields per job (an array: one per task).
    fn jobs(&self, id: &str) -> Vec<Vec<(String, String)>> {
        let out = Command::new("scontrol")
            .args(["show", "job", "-o", id])
            .env("SLURM_CONF", &self.conf)
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|line| {
                line.split_whitespace()
                    .filter_map(|kv| kv.split_once('='))
                    .map(|(k, v)| (k.to_string(), v.to_string()))
                    .collect()
            })
            .collect()
    }

    /// What to read when the jobs went wrong: their states, their output, the daemons' logs.
    fn diagnosis(&self, work: &Path, ids: &[&str]) -> String {
        let mut text = String::new();
        for id in ids {
            let out = Command::new("scontrol")
                .args(["show", "job", id])
                .env("SLURM_CONF", &self.conf)
                .output()
                .unwrap();
            text += &format!(
                "--- scontrol show job {id}\n{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        let mut outputs: Vec<PathBuf> = std::fs::read_dir(work.join("shards"))
            .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
            .unwrap_or_default();
        outputs.sort();
        outputs.push(work.join("merge.out"));
        let logs = ["slurmctld.log", "slurmd.log"].map(|l| self.dir.join("log").join(l));
        for file in outputs
            .iter()
            .filter(|p| p.extension().is_some_and(|e| e == "out"))
            .chain(&logs)
        {
            let body = std::fs::read_to_string(file).unwrap_or_else(|e| format!("({e})\n"));
            let lines: Vec<&str> = body.lines().collect();
            let tail = lines[lines.len().saturating_sub(30)..].join("\n");
            text += &format!("--- {} (last 30 lines)\n{tail}\n", file.display());
        }
        text
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new(workspace_root().join("scripts/slurm-local"))
            .args(["stop", "--dir", &s(&self.dir)])
            .output();
    }
}

fn field<'a>(job: &'a [(String, String)], key: &str) -> &'a str {
    job.iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.as_str())
        .unwrap_or("")
}

/// One validation submitted as the README does: its folder, its arguments, its jobs.
struct Submitted {
    work: PathBuf,
    /// `hymes validate`'s arguments but `--shard` and `--report`.
    args: Vec<String>,
    shards: u32,
    array_id: String,
    merge_id: String,
}

/// Fields of a job as `scontrol show job -o` prints them.
type Job = Vec<(String, String)>;

/// The README's job script and submission, run with `args` for `cand.wasm --tasks all` and
/// `shards` for its 8.
fn submit(cluster: &Cluster, name: &str, args: Vec<String>, shards: u32) -> Submitted {
    let work = support::scratch("slurm", name);
    let script = VALIDATE_SBATCH.replace("{validate}", &args[1..].join(" "));
    std::fs::write(work.join("validate.sbatch"), script).unwrap();
    let submit = SUBMIT.replace("{n}", &shards.to_string()) + "echo \"array $jid\"\n";
    let bin = Path::new(env!("CARGO_BIN_EXE_hymes")).parent().unwrap();
    let out = cluster
        .command("bash", &work, bin)
        .args(["-euo", "pipefail", "-c", &submit])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "submitting {name} failed ({}): {stdout}{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    // "Submitted batch job M" (the merge), then "array J" (`--parsable`: "J" or "J;cluster").
    let merge_id = stdout
        .lines()
        .find_map(|l| l.strip_prefix("Submitted batch job "))
        .unwrap_or_else(|| panic!("sbatch printed no job id for the merge: {stdout}"));
    let array_id = stdout
        .lines()
        .find_map(|l| l.strip_prefix("array "))
        .and_then(|l| l.split(';').next())
        .unwrap_or_else(|| panic!("sbatch --parsable printed no array id: {stdout}"));
    Submitted {
        work,
        array_id: array_id.trim().to_string(),
        merge_id: merge_id.trim().to_string(),
        args,
        shards,
    }
}

/// Wait (bounded) until every merge has ended; then each validation's array tasks and merge.
fn wait(cluster: &Cluster, all: &[&Submitted]) -> Vec<(Vec<Job>, Job)> {
    let diagnosis = || {
        all.iter()
            .map(|v| cluster.diagnosis(&v.work, &[&v.array_id, &v.merge_id]))
            .collect::<String>()
    };
    let started = Instant::now();
    loop {
        let merges: Vec<Option<Job>> = all
            .iter()
            .map(|v| cluster.jobs(&v.merge_id).into_iter().next())
            .collect();
        for job in merges.iter().flatten() {
            assert!(
                field(job, "Reason") != "DependencyNeverSatisfied",
                "merge job {} can never run:\n{}",
                field(job, "JobId"),
                diagnosis()
            );
        }
        let done = merges.iter().all(|m| {
            m.as_ref()
                .is_some_and(|j| FINAL.contains(&field(j, "JobState")))
        });
        if done {
            return all
                .iter()
                .zip(merges)
                .map(|(v, m)| (cluster.jobs(&v.array_id), m.unwrap()))
                .collect();
        }
        assert!(
            started.elapsed() < JOBS_TIMEOUT,
            "the jobs did not finish within {JOBS_TIMEOUT:?}:\n{}",
            diagnosis()
        );
        std::thread::sleep(Duration::from_secs(1));
    }
}

/// Checks one validation's jobs: array task I ended as `tasks[I-1]` (state, exit code), the merge
/// as `merge`, after the whole array; each shard's report holds its shard; the merged report
/// equals one machine's (`hymes validate` without `--shard`, exiting `merge`'s code) in
/// everything but `execution`. Returns the merged report.
fn check(
    cluster: &Cluster,
    v: &Submitted,
    (tasks, merge): &(Vec<Job>, Job),
    expected_tasks: &[(&str, &str)],
    expected_merge: (&str, &str),
) -> Value {
    let diagnosis = || cluster.diagnosis(&v.work, &[&v.array_id, &v.merge_id]);
    assert_eq!(expected_tasks.len(), v.shards as usize);
    let mut ran: Vec<(String, String, String)> = tasks
        .iter()
        .map(|t| {
            (
                field(t, "ArrayTaskId").to_string(),
                field(t, "JobState").to_string(),
                field(t, "ExitCode").to_string(),
            )
        })
        .collect();
    ran.sort();
    let expected: Vec<(String, String, String)> = (1..=v.shards)
        .zip(expected_tasks)
        .map(|(i, (state, code))| (i.to_string(), state.to_string(), code.to_string()))
        .collect();
    assert_eq!(
        ran,
        expected,
        "array tasks (id, state, exit code) as scontrol reports them:\n{}",
        diagnosis()
    );
    assert_eq!(
        (field(merge, "JobState"), field(merge, "ExitCode")),
        expected_merge,
        "the merge job:\n{}",
        diagnosis()
    );
    // The merge started once the whole array had ended (ISO times, to the second).
    for task in tasks {
        assert!(
            field(merge, "StartTime") >= field(task, "EndTime"),
            "the merge started at {} before array task {} ended at {}",
            field(merge, "StartTime"),
            field(task, "ArrayTaskId"),
            field(task, "EndTime")
        );
    }
    for i in 1..=v.shards {
        let output = std::fs::read_to_string(v.work.join(format!("shards/{i}.out"))).unwrap();
        assert!(!output.contains("panicked"), "shard {i}: {output}");
        let shard = json(&v.work.join(format!("shards/{i}.json")));
        assert_eq!(shard["execution"]["shards"], serde_json::json!([i]));
        assert_eq!(shard["execution"]["of"], v.shards);
    }

    let whole = v.work.join("whole.json");
    let mut args = v.args.clone();
    args.extend(["--report".into(), s(&whole)]);
    let run = hymes(&args);
    let merge_code: i32 = expected_merge.1.split(':').next().unwrap().parse().unwrap();
    assert_eq!(run.code, merge_code, "{}{}", run.stdout, run.stderr);

    let (mut a, mut b) = (json(&whole), json(&v.work.join("report.json")));
    let all: Vec<u32> = (1..=v.shards).collect();
    assert_eq!(b["execution"]["shards"], serde_json::json!(all));
    assert_eq!(b["execution"]["of"], v.shards);
    a.as_object_mut().unwrap().remove("execution");
    b.as_object_mut().unwrap().remove("execution");
    assert_eq!(a, b, "the merged report differs from one machine's");
    let junit = std::fs::read_to_string(v.work.join("report.xml")).unwrap();
    assert!(junit.contains("<testsuite"), "{junit}");
    b
}

fn report_check<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["checks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap_or_else(|| panic!("no check {name} in {report}"))
}

/// `hymes validate CANDIDATE ARGS..`, as a list.
fn validate(candidate: &str, args: &str) -> Vec<String> {
    ["validate", candidate]
        .into_iter()
        .chain(args.split(' '))
        .map(String::from)
        .collect()
}

#[test]
fn a_job_array_merged_by_a_dependent_job_equals_one_machine() {
    // The README's lines are the ones run here, but for the candidate, the tasks and N.
    let readme = std::fs::read_to_string(workspace_root().join("README.md")).unwrap();
    let script = VALIDATE_SBATCH.replace("{validate}", "cand.wasm --tasks all");
    let submit_lines = SUBMIT.replace("{n}", "8");
    assert!(
        readme.contains(&script) && readme.contains(&submit_lines),
        "README's Slurm lines differ from what this test runs:\n{script}\n{submit_lines}"
    );
    let Some(cluster) = Cluster::start() else {
        return;
    };

    // A passing candidate: 2 tasks x seeds 7 and 8 are 4 lockstep blocks (batch 8), so shard 1
    // of 3 gets two blocks, shards 2 and 3 one each.
    let passing = submit(
        &cluster,
        "passing",
        validate(
            &s(&fixtures().path("counting")),
            "--tasks real-button-count,count-sauce-cookies-drainer --episodes 2 --seed 7",
        ),
        3,
    );
    // A candidate that panics in seed 5 of this task, not in seed 4 (host/cli/tests/validate.rs):
    // both seeds are one block, so shard 1 of 2 runs both and exits 1 (`limits` fails), shard 2
    // runs none. `afterany` merges anyway, and the merged verdict is one machine's.
    let failing = submit(
        &cluster,
        "failing",
        validate(
            &s(&fixtures().path("midway")),
            "--tasks count-sauce-cookies-drainer --episodes 2 --seed 4",
        ),
        2,
    );
    let ended = wait(&cluster, &[&passing, &failing]);

    let merged = check(
        &cluster,
        &passing,
        &ended[0],
        &[("COMPLETED", "0:0"); 3],
        ("COMPLETED", "0:0"),
    );
    assert_eq!(merged["passed"], true);
    assert_eq!(merged["outcomes"].as_array().unwrap().len(), 4);
    assert_eq!(report_check(&merged, "determinism")["status"], "pass");

    let merged = check(
        &cluster,
        &failing,
        &ended[1],
        &[("FAILED", "1:0"), ("COMPLETED", "0:0")],
        ("FAILED", "1:0"),
    );
    assert_eq!(merged["passed"], false);
    let limits = report_check(&merged, "limits");
    assert_eq!(limits["status"], "fail");
    let reason = limits["reason"].as_str().unwrap();
    assert!(
        reason.contains("count-sauce-cookies-drainer seed 5 (episode 1): panic"),
        "{reason}"
    );

    // Clean up what passed (a failure keeps its folders to read).
    let dir = cluster.dir.clone();
    drop(cluster);
    let _ = std::fs::remove_dir_all(dir);
}
