//! The arena's demonstrations are labelled with its stage names (the policy's sub-instructions in
//! training); the bundled programs build their stages with the SDK's `skill_stage`. The two must
//! agree, or the steered policy is told words it was never trained on.

use hymes_arena::{Arena, TaskKind, registry};
use hymes_sdk::{Skill, skill_stage};

/// Every task the bench runs (its evaluation, demo, count 3 and 4 and three-object variants) at a
/// few seeds (the drawn pad, block and count name some stages).
fn every_stage_name() -> Vec<String> {
    let mut names = Vec::new();
    for task in registry() {
        let mut variants = vec![task.demo_variant(), task.with_count(3), task.with_count(4)];
        if let TaskKind::Transfer { objects, .. } = &task.kind {
            let mut three = objects.clone();
            three.push(hymes_arena::Item::Popcorn);
            variants.push(task.with_objects(&three));
        }
        variants.push(task);
        for v in &variants {
            for seed in 0..12 {
                names.extend(Arena::new(v, seed).stages().iter().map(|s| s.name.clone()));
            }
        }
    }
    names.sort();
    names.dedup();
    names
}

#[test]
fn every_arena_stage_is_an_sdk_skill_whose_sub_instruction_is_its_name() {
    let names = every_stage_name();
    assert!(names.len() > 20, "{names:?}");
    for name in &names {
        let skill = Skill::parse(name);
        assert!(
            !matches!(skill, Skill::Other(_) | Skill::Rest),
            "the arena's stage {name:?} is no skill the SDK knows"
        );
        let stage = skill_stage(&skill).build();
        assert_eq!(&stage.name, name);
        assert_eq!(
            &stage.instruction, name,
            "the SDK tells the policy {:?} in the stage the demos label {name:?}",
            stage.instruction
        );
    }
}

#[test]
fn stages_no_demonstration_is_labelled_with_give_no_sub_instruction() {
    let names = every_stage_name();
    for skill in [Skill::Rest, Skill::Other("read the card".into())] {
        let stage = skill_stage(&skill).build();
        assert!(
            !names.contains(&stage.name),
            "{:?} is an arena stage after all: give it its name",
            stage.name
        );
        assert_eq!(
            stage.instruction, "",
            "{:?}: the loop falls back to the task instruction only for an empty one",
            stage.name
        );
    }
}
