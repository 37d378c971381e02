//! The example program against the real arena: its first observations (with the cue card still on
//! the table) are enough for `init` to build the right plan.

use hymes_arena::registry;

fn task(id: &str) -> hymes_arena::Task {
    registry().into_iter().find(|t| t.id == id).unwrap()
}

#[test]
fn counting_program_reads_the_count_from_the_cue_card() {
    let mut program = crate::hostile::load("counting", crate::hostile::relaxed()).unwrap();
    let task = task("real-button-count");
    let mut counts = Vec::new();
    for seed in 0..10 {
        let obs = crate::seams::first_observation(&task, seed);
        let cue = obs.cue.clone().expect("the card shows at the start");
        let memory = program.init(&task.instruction, &obs).cloned().unwrap();
        let presses = memory
            .plan
            .iter()
            .filter(|s| s.name.starts_with("press"))
            .count();
        assert_eq!(presses as u32, first_number(&cue), "cue {cue:?}");
        // Every keypoint the plan steers to is one the arena grounds.
        program.select(&obs, &task.instruction).unwrap();
        counts.push(presses);
    }
    counts.sort_unstable();
    counts.dedup();
    assert!(
        counts.len() > 1,
        "the cue varies the count across seeds: {counts:?}"
    );
}

#[test]
fn counting_program_reads_the_count_from_the_instruction() {
    let mut program = crate::hostile::load("counting", crate::hostile::relaxed()).unwrap();
    let task = task("count-sauce-cookies-drainer");
    let obs = crate::seams::first_observation(&task, 0);
    let memory = program.init(&task.instruction, &obs).cloned().unwrap();
    let names: Vec<&str> = memory.plan.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "pick tomato sauce",
            "pour 1",
            "pour 2",
            "place tomato sauce in bowl drainer"
        ]
    );
    program.select(&obs, &task.instruction).unwrap();
}

/// The count a cue card shows ("press 2 times", "3", ...): its first number.
fn first_number(cue: &str) -> u32 {
    cue.split(|c: char| !c.is_ascii_digit())
        .find_map(|t| t.parse().ok())
        .unwrap_or(0)
}
