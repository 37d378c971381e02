//! Where a task's first memory-dependent decision lies: the first stage a Markovian policy must
//! remember something to get right (EVALUATION.md rule 3). A failed episode that stalls before
//! it failed at a motion, not at memory; a task whose baseline mostly fails there is
//! motor-limited and says nothing about memory.
//!
//! The stage follows from what each task asks and what its scene shows (the aliasing witnesses of
//! `tests/aliasing.rs` find the aliased moments on expert trajectories; that test checks that the
//! tasks with no memory stage here are exactly the ones without a witness):
//!
//! | task | first memory-dependent stage | why |
//! |---|---|---|
//! | transfer into a cabinet, two objects or more | the second pick | the cabinet hides which object already went |
//! | transfer onto plates, sequences into the basket | none | plates and the open basket show what they hold: no witness |
//! | pour N times | the stage after `pour 1` | after a pour the scene looks as before it: pour again or stop |
//! | microwave | putting the second object where the first was | the first object's spot is history once it is inside |
//! | observe and pick | the pick | the card is gone when the arm gets there |
//! | press N times | the stage after `press 1` | press again or stop: the count is the card's, long removed |
//! | put back | putting the block back on its pad | the pad it came from is history |

use crate::catalog::{Item, Kind};
use crate::stage::Stage;
use crate::tasks::{Task, TaskKind};

fn occluding(item: Item) -> bool {
    matches!(
        item.kind(),
        Kind::Container {
            occluding: true,
            ..
        }
    )
}

/// The index into `stages` (an episode's ordered stages for `task`) of the first stage whose
/// decision needs memory; `stages.len()` when that decision comes after the last stage (a count of
/// one: stopping is the memory), `None` when the task keeps its state in view (no aliasing
/// witness).
pub fn first_memory_stage(task: &Task, stages: &[Stage]) -> Option<usize> {
    let after = |name: &str| {
        stages
            .iter()
            .position(|s| s.name == name)
            .map(|k| (k + 1).min(stages.len()))
    };
    match &task.kind {
        // What was moved is in view unless the destination hides it (the basket and the plates
        // show what they hold; a cabinet does not).
        TaskKind::Transfer { objects, to, .. } => {
            (objects.len() >= 2 && occluding(*to)).then_some(2)
        }
        TaskKind::Pour { .. } => after("pour 1"),
        TaskKind::Microwave { second, first } => stages
            .iter()
            .position(|s| s.name == format!("place {} where {} was", second.name(), first.name())),
        TaskKind::ObservePick => Some(0),
        TaskKind::PressCount { .. } => after("press 1"),
        TaskKind::PutBack => stages
            .iter()
            .position(|s| s.name.starts_with("put red block back")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::Physics;
    use crate::registry;
    use crate::setup::Setup;

    #[test]
    fn every_task_names_its_memory_stage_by_kind() {
        let at = |id: &str, seed: u64| {
            let task = Task::by_id(id).expect("registered");
            let setup = Setup::new(&task, seed, &Physics::nominal());
            let k = first_memory_stage(&task, &setup.stages);
            (
                k.map(|k| setup.stages.get(k).map(|s| s.name.clone())),
                setup,
            )
        };
        let (k, setup) = at("transfer-pudding-butter-cabinet", 0);
        assert_eq!(k, Some(Some(setup.stages[2].name.clone())));
        assert!(setup.stages[2].name.starts_with("pick "));
        assert_eq!(at("transfer-butter-cheese-plate", 0).0, None);
        assert_eq!(at("sequence-butter-popcorn-basket", 0).0, None);
        assert_eq!(
            at("count-sauce-cookies-drainer", 0).0,
            Some(Some("pour 2".into()))
        );
        assert_eq!(
            at("real-button-count", 0)
                .0
                .map(|n| n.is_none_or(|n| n.starts_with("press "))),
            Some(true)
        );
        for task in registry() {
            let setup = Setup::new(&task, 3, &Physics::nominal());
            if let Some(k) = first_memory_stage(&task, &setup.stages) {
                assert!(k <= setup.stages.len(), "{}", task.id);
            }
        }
        // A single pour: stopping after it is the memory, past the last pour stage.
        let once = Task::by_id("count-sauce-cookies-drainer")
            .expect("registered")
            .with_count(1);
        let setup = Setup::new(&once, 0, &Physics::nominal());
        let k = first_memory_stage(&once, &setup.stages).expect("a memory stage");
        assert_eq!(setup.stages[k].name, "place tomato sauce in bowl drainer");
    }
}
