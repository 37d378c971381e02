//! Task sets: the bench's tables (the paper's Table 1, the ablation's six tasks, the
//! generalisation configurations), the tasks a validation runs, and which program family serves
//! a task.
//!
//! A program says what it serves in its artifact manifest's `tasks`: arena task ids or program
//! families (`counting`, `transfer`, ...). [`family`] is the arena's own classification of a task
//! by its kind, so a generalisation variant (`count-...-x3`) is served by the family of the task
//! it varies.

use hymes_arena::{Item, Task, TaskKind, registry};

use crate::EvalError;

/// The program family that serves a task (a crate in plugins/, named in its manifest's `tasks`).
pub fn family(task: &Task) -> &'static str {
    match task.kind {
        TaskKind::Transfer { .. } => "transfer",
        TaskKind::Pour { .. } | TaskKind::PressCount { .. } => "counting",
        TaskKind::Microwave { .. } => "microwave",
        TaskKind::ObservePick => "observe-pick",
        TaskKind::PutBack => "put-back",
    }
}

/// Whether a manifest's `tasks` (task ids or families) name `task`.
pub fn serves(manifest_tasks: &[String], task: &Task) -> bool {
    manifest_tasks
        .iter()
        .any(|w| *w == task.id || w == family(task))
}

/// The tasks a validation runs: `requested` ids (`all`: every registry task) or, when none are
/// requested, the registry tasks the program's manifest `tasks` name. `program` names it in the
/// error when neither says.
pub fn tasks_for(
    requested: &[String],
    manifest_tasks: Option<&[String]>,
    program: &str,
) -> Result<Vec<Task>, EvalError> {
    let all = registry();
    if requested.iter().any(|t| t == "all") {
        return Ok(all);
    }
    if !requested.is_empty() {
        let mut out = Vec::new();
        for id in requested {
            let task = Task::by_id(id).ok_or_else(|| EvalError::UnknownTask(id.clone()))?;
            if !out.contains(&task) {
                out.push(task);
            }
        }
        return Ok(out);
    }
    let Some(wanted) = manifest_tasks else {
        return Err(EvalError::NoTasks {
            program: program.into(),
            why: "it is no packed artifact with a manifest".into(),
        });
    };
    let out: Vec<Task> = all.into_iter().filter(|t| serves(wanted, t)).collect();
    if out.is_empty() {
        return Err(EvalError::NoTasks {
            program: program.into(),
            why: format!(
                "its manifest's tasks [{}] name no arena task or family",
                wanted.join(", ")
            ),
        });
    }
    Ok(out)
}

/// Six tasks for the ablation, as the paper's Table 3 uses six: two transfers, two counting, one
/// sequence, one occlusion.
pub const ABLATION_TASKS: [&str; 6] = [
    "transfer-butter-cheese-plate",
    "transfer-pudding-cheese-plate",
    "count-sauce-cookies-drainer",
    "count-butter-pour-drainer",
    "sequence-butter-popcorn-basket",
    "occlusion-butter-chocolate-microwave",
];

/// The tasks of the generalisation table: counts 3 and 4 of every counting task and of the
/// button, three-object transfers.
pub fn generalisation_tasks() -> Vec<Task> {
    let mut out = Vec::new();
    for t in registry() {
        match &t.kind {
            TaskKind::Pour { .. } | TaskKind::PressCount { .. } => {
                out.push(t.with_count(3));
                out.push(t.with_count(4));
            }
            TaskKind::Transfer { objects, .. } if objects.len() == 2 => {
                let third = [
                    Item::ChocolatePudding,
                    Item::Butter,
                    Item::CreamCheese,
                    Item::Popcorn,
                ]
                .into_iter()
                .find(|i| !objects.contains(i));
                if let Some(third) = third {
                    let mut three = objects.clone();
                    three.push(third);
                    let mut task = t.with_objects(&three);
                    task.id = format!("{}-3obj", t.id);
                    out.push(task);
                }
            }
            _ => {}
        }
    }
    out
}

/// Which of the bench's tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TaskSet {
    /// The paper's Table 1: every registry task.
    #[default]
    Main,
    /// Table 3: the six [`ABLATION_TASKS`] unless `only` names others.
    Ablation,
    /// Configurations absent from the demonstrations ([`generalisation_tasks`]).
    Generalisation,
    /// Table 3 over the generalisation configurations (only with `only`: none of
    /// [`ABLATION_TASKS`] is one).
    GeneralisationAblation,
}

/// The tasks of a bench table, only those `only` names when it names any (each must be in the
/// table).
pub fn bench_tasks(table: TaskSet, only: &[String]) -> Result<Vec<Task>, EvalError> {
    let mut tasks = match table {
        TaskSet::Generalisation | TaskSet::GeneralisationAblation => generalisation_tasks(),
        TaskSet::Main | TaskSet::Ablation => registry(),
    };
    if !only.is_empty() {
        if let Some(id) = only.iter().find(|id| !tasks.iter().any(|t| &t.id == *id)) {
            return Err(EvalError::NotInTable(id.clone()));
        }
        tasks.retain(|t| only.contains(&t.id));
    } else if matches!(table, TaskSet::Ablation | TaskSet::GeneralisationAblation) {
        tasks.retain(|t| ABLATION_TASKS.contains(&t.id.as_str()));
    }
    Ok(tasks)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_task_has_a_family() {
        for t in registry().iter().chain(&generalisation_tasks()) {
            assert!(!family(t).is_empty());
        }
        let g = generalisation_tasks();
        assert!(g.iter().any(|t| t.id.ends_with("-x3")));
        assert!(g.iter().any(|t| t.id.ends_with("-x4")));
        assert!(
            g.iter().any(
                |t| matches!(&t.kind, TaskKind::Transfer { objects, .. } if objects.len() == 3)
            )
        );
    }

    #[test]
    fn a_manifest_names_tasks_by_id_or_family() {
        let counting: Vec<String> = vec!["counting".into()];
        let tasks = tasks_for(&[], Some(&counting), "p.wasm").expect("tasks");
        assert!(!tasks.is_empty());
        assert!(tasks.iter().all(|t| family(t) == "counting"));
        let one: Vec<String> = vec!["real-button-count".into()];
        let tasks = tasks_for(&[], Some(&one), "p.wasm").expect("tasks");
        assert_eq!(tasks.len(), 1);
        // A generalisation variant is served by its family.
        let x3 = generalisation_tasks()
            .into_iter()
            .find(|t| t.id.ends_with("-x3"))
            .expect("a count-3 task");
        assert!(serves(&counting, &x3));
        assert!(!serves(&one, &x3));
    }

    #[test]
    fn without_tasks_or_a_manifest_the_error_says_what_to_pass() {
        let e = tasks_for(&[], None, "p.wasm").expect_err("no tasks");
        let text = e.to_string();
        assert!(
            text.contains("p.wasm")
                && text.contains("no packed artifact")
                && text.contains("--tasks"),
            "{text}"
        );
        let nothing: Vec<String> = vec!["juggling".into()];
        let e = tasks_for(&[], Some(&nothing), "p.wasm").expect_err("no tasks");
        assert!(e.to_string().contains("[juggling]"), "{e}");
        let e = tasks_for(&["no-such-task".into()], None, "p.wasm").expect_err("unknown");
        assert!(e.to_string().contains("no task \"no-such-task\""), "{e}");
        assert_eq!(
            tasks_for(&["all".into()], None, "p").expect("all"),
            registry()
        );
    }

    #[test]
    fn bench_tables_pick_their_tasks() {
        assert_eq!(bench_tasks(TaskSet::Main, &[]).expect("main"), registry());
        let ablation = bench_tasks(TaskSet::Ablation, &[]).expect("ablation");
        assert_eq!(ablation.len(), ABLATION_TASKS.len());
        let only = vec!["real-button-count".to_string()];
        assert_eq!(
            bench_tasks(TaskSet::Ablation, &only).expect("only").len(),
            1
        );
        let e = bench_tasks(TaskSet::Generalisation, &only).expect_err("not in the table");
        assert!(e.to_string().contains("in this table"), "{e}");
        assert!(
            !bench_tasks(TaskSet::Generalisation, &[])
                .expect("g")
                .is_empty()
        );
    }
}
