//! # Observe and pick: pick up the block of the colour a card showed
//!
//! The memory program for the real-robot task "look at the card, then pick up the block of the
//! colour it shows". The card is on the table for the first steps only; `init` reads its colour
//! (`cue`) and binds the block it names (`target`) with its position, and every later stage steers
//! to that block, which the policy alone cannot tell from the others once the card is gone.

use hymes_sdk::*;

struct ObservePick;

const ABOVE_M: f64 = 0.04;
/// The lift stage's target: this far above where the block lay, metres.
const LIFT_ABOVE_M: f64 = 0.10;
const GRASP_RADIUS_M: f64 = 0.035;
const LIFTED_M: f64 = 0.02;
/// "Lifted": the block at least this far above where it lay, metres (the arena asks for its grasp
/// point above 8 cm).
const HELD_UP_M: f64 = 0.07;

/// The keypoint the cue names: "green" -> "green block" (a name that has the cue as a word, a block
/// preferred).
fn block_for(cue: &str, obs: &Observation) -> Option<String> {
    let colour = cue.trim().to_ascii_lowercase();
    let named: Vec<&str> = obs
        .names()
        .filter(|name| mentions(name, [colour.as_str()]).len() == 1)
        .collect();
    named
        .iter()
        .find(|name| name.contains("block"))
        .or(named.first())
        .map(|name| name.to_string())
}

impl Program for ObservePick {
    fn init(_instruction: String, obs: Observation) -> Result<Memory, String> {
        let cue = obs
            .cue
            .clone()
            .ok_or("no cue card in the first observation: nothing says which colour")?;
        let target = block_for(&cue, &obs)
            .ok_or_else(|| format!("no block of the colour {cue:?} in the scene"))?;
        let plan = [
            Skill::Pick {
                object: target.clone(),
            },
            Skill::Lift {
                object: target.clone(),
            },
        ]
        .iter()
        .map(|s| skill_stage(s).build())
        .collect::<Vec<_>>();
        let mut memory = Memory::new(plan);
        memory.bind_text("cue", cue.trim());
        memory.bind_text("target", &target);
        memory.remember_position(&obs, &target);
        Ok(memory)
    }

    fn select(
        memory: &Memory,
        _obs: Observation,
        _instruction: &str,
    ) -> Result<Constraint, String> {
        let rest = memory.text("target").and_then(|t| memory.seen(t));
        let term = match (memory.skill(), rest) {
            (Some(Skill::Pick { .. }), Some(rest)) => Some(reach_above(rest, ABOVE_M)),
            (Some(Skill::Lift { .. }), Some(rest)) => Some(reach_above(rest, LIFT_ABOVE_M)),
            _ => None,
        };
        Ok(term.map_or_else(Constraint::none, Constraint::from))
    }

    fn verify(memory: &Memory, evidence: Evidence) -> Result<Judgment, String> {
        let held = |object: &str, lifted: f64| {
            memory
                .seen(object)
                .is_some_and(|rest| holding(&evidence, object, &rest, lifted, GRASP_RADIUS_M))
        };
        Ok(match memory.skill() {
            Some(Skill::Pick { object }) => judge_rule(
                held(&object, LIFTED_M),
                &evidence,
                &format!("holding the {object}"),
            ),
            Some(Skill::Lift { object }) => judge_rule(
                held(&object, HELD_UP_M),
                &evidence,
                &format!("holding the {object} up"),
            ),
            Some(_) => judge_rule(false, &evidence, "a stage this program does not know"),
            None => judge_rule(true, &evidence, "plan complete"),
        })
    }
}

export_program!(ObservePick);
