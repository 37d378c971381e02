//! The failure digest: what the agent reads of the current program's rollouts, in Markdown.
//!
//! Per task its TSR and CSR; then, for each failed episode (TSR 0; at most
//! [`MAX_EPISODES`]), how it ended and why (the goal, the plan claimed done, the step limit, a
//! program failure with its kind and message), the scorer's stage verdicts, the program's stage
//! transitions, the PACE decisions of the stage it ended in (judgment, its reason, the vote), the
//! memory at the end, and the last control steps (end effector, gripper, constraint value,
//! events). Then the verdicts: the current program's checks and why the last candidate was
//! rejected, with the end of its build's output when it did not build. Everything comes from
//! hymes-eval's report (its checks and per-episode outcomes) and the trace its validation
//! recorded ([`hymes_loop::TraceReader`]); nothing of the simulator's internals beyond what a
//! report shows.

use std::fmt::Write as _;
use std::path::Path;

use hymes_loop::record::{EpisodeOutcome, StepRecord};
use hymes_loop::{RecordedEpisode, TraceReader};
use hymes_runtime::types::{Memory, Value};

use crate::validation::Evaluation;

/// Failed episodes described in full; the rest are listed in a line each.
pub const MAX_EPISODES: usize = 4;
/// PACE decisions shown per episode.
const MAX_QUERIES: usize = 8;
/// Last control steps shown per episode.
const LAST_STEPS: usize = 6;

fn yes(b: bool) -> &'static str {
    if b { "done" } else { "not done" }
}

fn memory_line(m: &Memory) -> String {
    let stage = m.plan.get(m.active as usize).map_or_else(
        || "none (plan complete)".to_string(),
        |s| format!("{:?}", s.name),
    );
    let mut out = format!("active stage {} of {}: {stage}", m.active, m.plan.len());
    if !m.counters.is_empty() {
        let c: Vec<String> = m
            .counters
            .iter()
            .map(|c| format!("{}={}", c.name, c.value))
            .collect();
        let _ = write!(out, "; counters {}", c.join(", "));
    }
    if !m.latches.is_empty() {
        let l: Vec<String> = m
            .latches
            .iter()
            .map(|l| format!("{}={}", l.name, l.value))
            .collect();
        let _ = write!(out, "; latches {}", l.join(", "));
    }
    if !m.bindings.is_empty() {
        let b: Vec<String> = m
            .bindings
            .iter()
            .map(|b| {
                let v = match &b.value {
                    Value::Text(t) => format!("{t:?}"),
                    Value::Number(x) => format!("{x:.3}"),
                    Value::Point(p) => format!("({:.3}, {:.3}, {:.3})", p.x, p.y, p.z),
                };
                format!("{}={v}", b.name)
            })
            .collect();
        let _ = write!(out, "; bindings {}", b.join(", "));
    }
    out
}

fn step_line(s: &StepRecord) -> String {
    let [x, y, z] = s.ee_position;
    let mut line = format!(
        "step {}: ee ({x:.3}, {y:.3}, {z:.3}) m, gripper {:.2}",
        s.control_step, s.gripper
    );
    if let Some(v) = s.constraint_value {
        let _ = write!(line, ", R {v:.4}");
    }
    if let Some(l) = s.lambda {
        let _ = write!(line, ", lambda {l:.1}");
    }
    if s.envelope != "passed" {
        let _ = write!(line, ", envelope {}", s.envelope);
    }
    if s.event {
        line.push_str(", EVENT (stage complete)");
    }
    line
}

fn episode_section(out: &mut String, o: &EpisodeOutcome, e: Option<&RecordedEpisode>) {
    let _ = writeln!(
        out,
        "\n### {} seed {} (episode {}): TSR {:.0}, CSR {:.2}, ended by {} after {} control steps\n",
        o.task, o.seed, o.index, o.tsr, o.csr, o.ended, o.control_steps
    );
    if let Some(e) = e {
        let _ = writeln!(out, "- instruction: {:?}", e.meta.instruction);
    }
    if let Some(f) = &o.failure {
        let _ = writeln!(
            out,
            "- program failure: {} at control step {}: {}",
            f.kind, f.control_step, f.message
        );
    }
    if o.ended == "plan done" {
        let _ = writeln!(
            out,
            "- the program claimed its plan done, but the task's goal does not hold"
        );
    }
    let stages: Vec<String> = o
        .stages
        .iter()
        .map(|(s, done)| format!("{s:?} {}", yes(*done)))
        .collect();
    let _ = writeln!(out, "- the scorer's stages: {}", stages.join(", "));
    if o.transitions.is_empty() {
        let _ = writeln!(out, "- the program made no stage transition");
    } else {
        let t: Vec<String> = o
            .transitions
            .iter()
            .map(|(step, stage)| format!("step {step} left {stage:?}"))
            .collect();
        let _ = writeln!(out, "- the program's transitions: {}", t.join("; "));
    }
    let Some(e) = e else {
        let _ = writeln!(out, "- (no trace of this episode)");
        return;
    };
    if let Some(m) = e.steps.last().and_then(|s| s.memory_after.as_ref()) {
        let _ = writeln!(out, "- memory at the end: {}", memory_line(m));
    } else if let Some(m) = &e.meta.initial_memory {
        let _ = writeln!(out, "- memory after init: {}", memory_line(m));
    }
    // The PACE decisions of the stage the episode ended in.
    let last_active = e
        .steps
        .last()
        .and_then(|s| s.memory.as_ref())
        .map(|m| m.active);
    let queries: Vec<&StepRecord> = e
        .steps
        .iter()
        .filter(|s| s.query.is_some() && s.memory.as_ref().map(|m| m.active) == last_active)
        .collect();
    if !queries.is_empty() {
        let _ = writeln!(
            out,
            "- PACE in the last stage (last {} of {} queries):",
            queries.len().min(MAX_QUERIES),
            queries.len()
        );
        for s in queries.iter().rev().take(MAX_QUERIES).rev() {
            if let Some(q) = &s.query {
                let vlm = q
                    .evidence
                    .vlm
                    .as_ref()
                    .map(|v| format!(", VLM {} ({:.2})", yes(v.done), v.confidence))
                    .unwrap_or_default();
                let _ = writeln!(
                    out,
                    "  - step {}: verify {} (proprio {}) {:?}{vlm}; vote {} of {} yes (k {}){}",
                    s.control_step,
                    yes(q.judgment.done),
                    yes(q.judgment.proprio),
                    q.judgment.reason,
                    q.decision.yes,
                    q.decision.w,
                    q.decision.k,
                    if q.decision.event { ": EVENT" } else { "" }
                );
            }
        }
    }
    let _ = writeln!(out, "- the last control steps:");
    let start = e.steps.len().saturating_sub(LAST_STEPS);
    for s in &e.steps[start..] {
        let _ = writeln!(out, "  - {}", step_line(s));
    }
}

/// The digest of `evaluation` (its trace read back), with `verdict`: why the last candidate
/// was rejected, if one was, and `build_log`: the end of its build's output, if it did not build.
pub fn digest(evaluation: &Evaluation, verdict: Option<&str>, build_log: Option<&str>) -> String {
    let mut out = String::from("# Failure digest\n\n");
    let report = &evaluation.report;
    let s = &report.settings.protocol;
    let seeds: Vec<String> = s
        .tasks
        .iter()
        .map(|t| format!("{} seeds {}..={}", t.id, t.seeds[0], t.seeds[1]))
        .collect();
    let _ = writeln!(
        out,
        "The current program ({}) on development seeds ({}), actor {}:\n",
        report.program.digest.get(..12).unwrap_or_default(),
        seeds.join(", "),
        s.actor
    );
    let _ = writeln!(out, "| task | episodes | TSR | CSR | program failures |");
    let _ = writeln!(out, "|---|---|---|---|---|");
    for sc in &report.scores {
        let _ = writeln!(
            out,
            "| {} | {} | {:.3} | {:.3} | {} |",
            if sc.task == "*" { "all" } else { &sc.task },
            sc.episodes,
            sc.tsr,
            sc.csr,
            sc.failures
        );
    }
    let trace = evaluation
        .trace
        .as_deref()
        .map(|p| (p, TraceReader::open(p)));
    let episodes: Vec<RecordedEpisode> = match &trace {
        Some((_, Ok(t))) => t.episodes.clone(),
        _ => Vec::new(),
    };
    if let Some((p, Err(e))) = &trace {
        let _ = writeln!(out, "\n(The trace {} could not be read: {e})", show(p));
    }
    let failed: Vec<&EpisodeOutcome> = report.outcomes.iter().filter(|o| o.tsr < 1.0).collect();
    let _ = writeln!(
        out,
        "\n## Failed episodes: {} of {}\n",
        failed.len(),
        report.outcomes.len()
    );
    for o in failed.iter().take(MAX_EPISODES) {
        let e = episodes.iter().find(|e| e.meta.index == o.index);
        episode_section(&mut out, o, e);
    }
    if failed.len() > MAX_EPISODES {
        let _ = writeln!(out, "\nThe other failed episodes:\n");
        for o in &failed[MAX_EPISODES..] {
            let why = o
                .failure
                .as_ref()
                .map(|f| format!(": {} ({})", f.kind, f.message))
                .unwrap_or_default();
            let _ = writeln!(
                out,
                "- {} seed {}: ended by {} at control step {}, CSR {:.2}{why}",
                o.task, o.seed, o.ended, o.control_steps, o.csr
            );
        }
    }
    let _ = writeln!(out, "\n## Verdicts\n");
    for c in &report.checks {
        let _ = writeln!(out, "- {} {}: {}", c.status.tag(), c.name, c.reason);
    }
    if let Some(v) = verdict {
        let _ = writeln!(out, "- the last candidate was rejected: {v}");
    }
    if let Some(log) = build_log {
        let _ = writeln!(
            out,
            "\n## The last candidate's build errors\n\nThe end of its build's output:\n\n```text\n{}\n```",
            log.trim_end().replace("```", "'''")
        );
    }
    if let Some(p) = &evaluation.trace {
        let _ = writeln!(
            out,
            "\nThe whole trace: {} (`hymes replay {} --program <candidate.wasm>` shows where a \
             revision's stage transitions would differ).",
            show(p),
            show(p)
        );
    }
    out
}

fn show(p: &Path) -> String {
    p.display().to_string()
}

#[cfg(test)]
mod tests {
    use hymes_eval::{Check, Execution, ReportInputs, Settings, Status, assemble};
    use hymes_loop::record::{Failure, Identity, Mode};
    use hymes_loop::{Actor, LoopConfig, Protocol, TaskProtocol};

    use super::*;

    fn outcome(index: u32, tsr: f64, ended: &str, failure: Option<Failure>) -> EpisodeOutcome {
        EpisodeOutcome {
            index,
            task: "real-button-count".into(),
            category: "real".into(),
            seed: 10_000 + u64::from(index),
            mode: Mode::Hymes,
            csr: if tsr > 0.0 { 1.0 } else { 0.5 },
            tsr,
            stages: vec![
                ("press 1".into(), true),
                ("return to rest".into(), tsr > 0.0),
            ],
            memory_stage: Some(1),
            control_steps: 18,
            arena_steps: 72,
            ended: ended.into(),
            failure,
            transitions: vec![(9, "press 1".into())],
            fuel_peak: 1,
            episode_fuel: 1,
            memory_peak: 1,
            held_chunks: 0,
            clamped_chunks: 0,
            digest: String::new(),
        }
    }

    #[test]
    fn the_digest_says_how_each_failed_episode_ended_and_the_verdicts() {
        let id = Identity {
            name: "p.wasm".into(),
            digest: "0123456789abcdef".into(),
        };
        let outcomes = vec![
            outcome(0, 1.0, "goal", None),
            outcome(1, 0.0, "plan done", None),
            outcome(
                2,
                0.0,
                "failure",
                Some(Failure {
                    control_step: 0,
                    kind: "out-of-fuel".into(),
                    message: "`select` used more than its budget".into(),
                }),
            ),
        ];
        let task = TaskProtocol {
            id: "real-button-count".into(),
            category: "real".into(),
            episodes: 3,
            seeds: [10_000, 10_002],
            step_limit: 400,
            policy: id.clone(),
            program: Some(id.clone()),
        };
        let report = assemble(ReportInputs {
            program: id.clone(),
            reference: None,
            policy: id,
            settings: Settings {
                tasks: vec!["real-button-count".into()],
                episodes: Some(3),
                seed: 10_000,
                jobs: 3,
                batch: 8,
                actor: "expert".into(),
                trust_policy: false,
                min_tsr: 0.0,
                min_csr: 0.0,
                max_regression: None,
                min_gain: 0.0,
                protocol: Protocol::new(&LoopConfig::default(), Actor::Expert, vec![task]),
            },
            load: Check::new(
                "load",
                Status::Pass,
                "loads; implements hymes:program@0.3.0",
            ),
            trust: Check::new("trust", Status::Skip, "no --trust"),
            outcomes,
            reference_outcomes: vec![],
            determinism: vec![],
            execution: Execution {
                shards: vec![1],
                of: 1,
                seconds: 0.0,
            },
        });
        let evaluation = Evaluation {
            report,
            trace: None,
        };
        let d = digest(
            &evaluation,
            Some("the candidate does not build: cargo could not build it"),
            Some("error[E0425]: cannot find value `not_a_radius` in this scope\n```"),
        );
        for expected in [
            "real-button-count seeds 10000..=10002",
            "| all | 3 | 0.333 |",
            "## Failed episodes: 2 of 3",
            "seed 10001 (episode 1): TSR 0, CSR 0.50, ended by plan done",
            "claimed its plan done, but the task's goal does not hold",
            "\"return to rest\" not done",
            "step 9 left \"press 1\"",
            "program failure: out-of-fuel at control step 0",
            "FAIL limits: 1 of 3 episodes",
            "the last candidate was rejected: the candidate does not build",
            "## The last candidate's build errors",
            "```text\nerror[E0425]: cannot find value `not_a_radius` in this scope\n'''\n```",
        ] {
            assert!(d.contains(expected), "no {expected:?} in\n{d}");
        }
        assert!(
            !d.contains("seed 10000 (episode 0)"),
            "a passing episode is no failure"
        );
    }
}
