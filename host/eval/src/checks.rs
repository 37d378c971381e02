//! The checks, computed from a report's inputs alone: the same function makes a one-machine
//! report and recomputes a merged one, so the two agree in everything but `execution`.

use hymes_loop::record::{EpisodeOutcome, Identity};
use hymes_runtime::Limits;

use crate::report::{Check, Execution, Report, Rerun, Settings, Status, TaskScore};

/// A report's inputs, before the checks are computed.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportInputs {
    pub program: Identity,
    pub reference: Option<Identity>,
    pub policy: Identity,
    pub settings: Settings,
    pub load: Check,
    pub trust: Check,
    pub outcomes: Vec<EpisodeOutcome>,
    pub reference_outcomes: Vec<EpisodeOutcome>,
    pub determinism: Vec<Rerun>,
    pub execution: Execution,
}

fn mean(xs: impl Iterator<Item = f64>) -> (usize, f64) {
    let (mut n, mut sum) = (0usize, 0.0);
    for x in xs {
        n += 1;
        sum += x;
    }
    (n, if n == 0 { 0.0 } else { sum / n as f64 })
}

fn score_of(task: &str, outcomes: &[&EpisodeOutcome], reference: &[&EpisodeOutcome]) -> TaskScore {
    let (n, csr) = mean(outcomes.iter().map(|o| o.csr));
    let (_, tsr) = mean(outcomes.iter().map(|o| o.tsr));
    let (rn, rtsr) = mean(reference.iter().map(|o| o.tsr));
    TaskScore {
        task: task.into(),
        episodes: n,
        csr,
        tsr,
        failures: outcomes.iter().filter(|o| o.failure.is_some()).count(),
        reference_tsr: (rn > 0).then_some(rtsr),
    }
}

/// The checks, computed from the inputs alone (so a merge recomputes them exactly).
pub fn assemble(mut p: ReportInputs) -> Report {
    p.outcomes.sort_by_key(|o| o.index);
    p.reference_outcomes.sort_by_key(|o| o.index);
    p.determinism.sort_by_key(|r| r.index);
    let loaded = p.load.status == Status::Pass;
    let s = &p.settings;

    let mut scores: Vec<TaskScore> = s
        .tasks
        .iter()
        .map(|t| {
            let ours: Vec<&EpisodeOutcome> = p.outcomes.iter().filter(|o| &o.task == t).collect();
            let theirs: Vec<&EpisodeOutcome> = p
                .reference_outcomes
                .iter()
                .filter(|o| &o.task == t)
                .collect();
            score_of(t, &ours, &theirs)
        })
        .filter(|t| t.episodes > 0)
        .collect();
    let overall = score_of(
        "*",
        &p.outcomes.iter().collect::<Vec<_>>(),
        &p.reference_outcomes.iter().collect::<Vec<_>>(),
    );

    let limits = if !loaded {
        Check::new("limits", Status::Skip, "not run: the program did not load")
    } else {
        let fuel = p.outcomes.iter().map(|o| o.fuel_peak).max().unwrap_or(0);
        let episode = p.outcomes.iter().map(|o| o.episode_fuel).max().unwrap_or(0);
        let memory = p.outcomes.iter().map(|o| o.memory_peak).max().unwrap_or(0);
        let limits = Limits::default();
        let share = |used: u64, budget: u64| used as f64 * 100.0 / budget.max(1) as f64;
        let peaks = format!(
            "fuel peak {fuel} per call ({:.2}% of {}), {episode} per episode ({:.2}% of {}), \
             memory peak {memory} bytes",
            share(fuel, limits.fuel),
            limits.fuel,
            share(episode, limits.episode_fuel),
            limits.episode_fuel
        );
        let failed: Vec<String> = p
            .outcomes
            .iter()
            .filter_map(|o| {
                o.failure.as_ref().map(|f| {
                    format!(
                        "{} seed {} (episode {}): {} at control step {}: {}",
                        o.task, o.seed, o.index, f.kind, f.control_step, f.message
                    )
                })
            })
            .collect();
        match failed.first() {
            None => Check::new(
                "limits",
                Status::Pass,
                format!(
                    "no trap or limit hit in {} episodes; {peaks}",
                    p.outcomes.len()
                ),
            ),
            Some(first) => Check {
                name: "limits".into(),
                status: Status::Fail,
                reason: format!(
                    "{} of {} episodes ended by a program failure; first: {first}; {peaks}",
                    failed.len(),
                    p.outcomes.len()
                ),
                details: failed,
            },
        }
    };

    let determinism = if !loaded {
        Check::new(
            "determinism",
            Status::Skip,
            "not run: the program did not load",
        )
    } else if p.determinism.is_empty() {
        Check::new(
            "determinism",
            Status::Skip,
            "no determinism episode (the first of each task) in these jobs",
        )
    } else {
        let differ: Vec<String> = p
            .determinism
            .iter()
            .filter(|r| r.digest != r.rerun_digest)
            .map(|r| {
                format!(
                    "{} seed {} (episode {}): digest {} then {}",
                    r.task, r.seed, r.index, r.digest, r.rerun_digest
                )
            })
            .collect();
        let names: Vec<String> = p
            .determinism
            .iter()
            .map(|r| format!("{} seed {}", r.task, r.seed))
            .collect();
        if differ.is_empty() {
            Check::new(
                "determinism",
                Status::Pass,
                format!(
                    "the same digest when run again on its own: {}",
                    names.join(", ")
                ),
            )
        } else {
            Check {
                name: "determinism".into(),
                status: Status::Fail,
                reason: format!(
                    "{} of {} episodes differ when run again: {}",
                    differ.len(),
                    p.determinism.len(),
                    differ[0]
                ),
                details: differ,
            }
        }
    };

    let scores_check = if !loaded {
        Check::new("scores", Status::Skip, "not run: the program did not load")
    } else if overall.episodes == 0 {
        Check::new("scores", Status::Skip, "no episodes in these jobs")
    } else {
        let ok = overall.tsr >= s.min_tsr && overall.csr >= s.min_csr;
        Check {
            name: "scores".into(),
            status: if ok { Status::Pass } else { Status::Fail },
            reason: format!(
                "TSR {:.3} (min {:.3}), CSR {:.3} (min {:.3}) over {} episodes",
                overall.tsr, s.min_tsr, overall.csr, s.min_csr, overall.episodes
            ),
            details: scores
                .iter()
                .map(|t| {
                    format!(
                        "{}: TSR {:.3} CSR {:.3} over {} episodes",
                        t.task, t.tsr, t.csr, t.episodes
                    )
                })
                .collect(),
        }
    };

    let reference = match (&p.reference, s.max_regression) {
        (None, _) | (_, None) => Check::new("reference", Status::Skip, "no --reference"),
        (Some(_), Some(_)) if !loaded => Check::new(
            "reference",
            Status::Skip,
            "not run: the program did not load",
        ),
        (Some(_), Some(_)) if overall.episodes == 0 => {
            Check::new("reference", Status::Skip, "no episodes in these jobs")
        }
        (Some(r), Some(z)) => {
            let theirs = overall.reference_tsr.unwrap_or(0.0);
            let drop = theirs - overall.tsr;
            let gain = s.min_gain;
            let ok = drop <= z + 1e-12 && (gain == 0.0 || -drop + 1e-12 >= gain);
            let reason = if gain == 0.0 {
                format!(
                    "TSR {:.3} vs {:.3} for the reference {}: regression {:.3} (max {:.3})",
                    overall.tsr, theirs, r.name, drop, z
                )
            } else if ok {
                format!(
                    "TSR {:.3} vs {:.3} for the reference {}: gain {:.3} (min {gain:.3})",
                    overall.tsr, theirs, r.name, -drop
                )
            } else {
                format!(
                    "TSR {:.3} is not at least the reference's {:.3} + min gain {gain:.3} \
                     (the reference: {})",
                    overall.tsr, theirs, r.name
                )
            };
            Check {
                name: "reference".into(),
                status: if ok { Status::Pass } else { Status::Fail },
                reason,
                details: scores
                    .iter()
                    .map(|t| {
                        format!(
                            "{}: TSR {:.3} vs reference {:.3}",
                            t.task,
                            t.tsr,
                            t.reference_tsr.unwrap_or(0.0)
                        )
                    })
                    .collect(),
            }
        }
    };

    scores.push(overall);
    let checks = vec![
        p.load.clone(),
        p.trust.clone(),
        limits,
        determinism,
        scores_check,
        reference,
    ];
    Report {
        hymes_version: env!("CARGO_PKG_VERSION").into(),
        passed: checks.iter().all(|c| c.status != Status::Fail),
        program: p.program,
        reference: p.reference,
        policy: p.policy,
        settings: p.settings,
        checks,
        scores,
        load: p.load,
        trust: p.trust,
        outcomes: p.outcomes,
        reference_outcomes: p.reference_outcomes,
        determinism: p.determinism,
        execution: p.execution,
    }
}
