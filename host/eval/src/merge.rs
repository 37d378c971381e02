//! Merging shard reports into the report one machine would have written: the shards must be of
//! one validation (same program, reference, policy, settings, shard count and hymes version),
//! each shard exactly once, none missing; the checks are recomputed from their episodes.

use std::collections::BTreeMap;

use crate::checks::{ReportInputs, assemble};
use crate::report::{Check, Execution, Report, Status};

/// Why shard reports do not merge; each names the reports by their labels.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MergeError {
    #[error("no reports to merge")]
    Empty,
    #[error("{first} and {other} are not shards of one validation: their {what} differ")]
    NotOneValidation {
        first: String,
        other: String,
        what: &'static str,
    },
    #[error("shard {index}/{of} appears twice: in {first} and {second}")]
    Duplicate {
        index: u32,
        of: u32,
        first: String,
        second: String,
    },
    #[error("incomplete: shard(s) {} missing from the reports", missing.join(", "))]
    Missing { missing: Vec<String> },
}

/// [`merge_labelled`] with the reports labelled `report 1`, `report 2`, ... in slice order.
pub fn merge(reports: &[Report]) -> Result<Report, MergeError> {
    let labelled: Vec<(String, Report)> = reports
        .iter()
        .enumerate()
        .map(|(i, r)| (format!("report {}", i + 1), r.clone()))
        .collect();
    merge_labelled(&labelled)
}

/// The shard reports (any order), each with a label errors name it by (its file), merged.
pub fn merge_labelled<S: AsRef<str>>(shards: &[(S, Report)]) -> Result<Report, MergeError> {
    let Some((first_label, first)) = shards.first() else {
        return Err(MergeError::Empty);
    };
    let first_label = first_label.as_ref();
    let of = first.execution.of;
    let mut owner: BTreeMap<u32, &str> = BTreeMap::new();
    for (label, r) in shards {
        let label = label.as_ref();
        let same = [
            ("shard count", r.execution.of == of),
            ("hymes version", r.hymes_version == first.hymes_version),
            ("program", r.program == first.program),
            ("reference", r.reference == first.reference),
            ("policy", r.policy == first.policy),
            ("settings", r.settings == first.settings),
        ];
        if let Some((what, _)) = same.iter().find(|(_, ok)| !ok) {
            return Err(MergeError::NotOneValidation {
                first: first_label.into(),
                other: label.into(),
                what,
            });
        }
        for &i in &r.execution.shards {
            if let Some(other) = owner.insert(i, label) {
                return Err(MergeError::Duplicate {
                    index: i,
                    of,
                    first: other.into(),
                    second: label.into(),
                });
            }
        }
    }
    let missing: Vec<String> = (1..=of)
        .filter(|i| !owner.contains_key(i))
        .map(|i| format!("{i}/{of}"))
        .collect();
    if !missing.is_empty() {
        return Err(MergeError::Missing { missing });
    }
    // Load and trust are the same artifact everywhere; a failure anywhere stands.
    let pick = |get: fn(&Report) -> &Check| -> Check {
        shards
            .iter()
            .map(|(_, r)| get(r))
            .find(|c| c.status == Status::Fail)
            .unwrap_or_else(|| get(first))
            .clone()
    };
    let load = pick(|r| &r.load);
    let trust = pick(|r| &r.trust);
    let seconds = shards.iter().map(|(_, r)| r.execution.seconds).sum();
    let mut outcomes = Vec::new();
    let mut reference_outcomes = Vec::new();
    let mut determinism = Vec::new();
    for (_, r) in shards {
        outcomes.extend(r.outcomes.iter().cloned());
        reference_outcomes.extend(r.reference_outcomes.iter().cloned());
        determinism.extend(r.determinism.iter().cloned());
    }
    Ok(assemble(ReportInputs {
        program: first.program.clone(),
        reference: first.reference.clone(),
        policy: first.policy.clone(),
        settings: first.settings.clone(),
        load,
        trust,
        outcomes,
        reference_outcomes,
        determinism,
        execution: Execution {
            shards: (1..=of).collect(),
            of,
            seconds,
        },
    }))
}
