//! # Transfer: move objects from one container into another
//!
//! The memory program for the arena's transferring tasks ("move the chocolate pudding and the
//! butter from cabinet 1 to cabinet 2") and sequence tasks ("put the butter, then the popcorn in the
//! basket, in that order"). Both list their objects in the order the stages run: pick the first,
//! place it in the destination, pick the next, ...
//!
//! What must be remembered: which objects are already transferred. The containers occlude, so the
//! policy sees neither the objects waiting in the source nor those already in the destination; the
//! program binds each object's last-seen position at init (`seen <object>`), keeps a `done
//! <object>` latch per object, and steers to the next object that is not done, then to the
//! destination.

use hymes_sdk::*;

struct Transfer;

/// Steering target height above a keypoint, metres (the arena policy follows this best).
const ABOVE_M: f64 = 0.04;
/// A held object is this close to the end effector, metres.
const GRASP_RADIUS_M: f64 = 0.035;
/// A held object has come up at least this far from where it lay, metres.
const LIFTED_M: f64 = 0.02;
/// A released object counts as in a container when its keypoint is this close to the
/// container's centre along x and y, metres.
const CONTAINER_HALF_M: f64 = 0.045;

/// The parsed instruction: objects in stage order, the source (when named) and the destination.
struct Parsed {
    objects: Vec<String>,
    from: Option<String>,
    to: String,
    ordered: bool,
}

fn parse(instruction: &str) -> Result<Parsed, String> {
    let text = instruction.trim().trim_end_matches('.');
    if let (Some(list), Some(from), Some(to)) = (
        between(text, "move ", " from "),
        between(text, " from ", " to "),
        after(text, " to "),
    ) {
        return Ok(Parsed {
            objects: split_list(list),
            from: Some(strip_article(from).to_string()),
            to: strip_article(to).to_string(),
            ordered: false,
        });
    }
    if let (Some(list), Some(to)) = (between(text, "put ", " in the "), after(text, " in the ")) {
        let ordered = text.contains("in that order");
        let to = to.split(',').next().unwrap_or(to);
        return Ok(Parsed {
            objects: split_list(list),
            from: None,
            to: strip_article(to).to_string(),
            ordered,
        });
    }
    Err(format!(
        "not a transfer instruction: {instruction:?} (expected \"move ... from ... to ...\" or \"put ... in the ...\")"
    ))
}

impl Program for Transfer {
    fn init(instruction: String, obs: Observation) -> Result<Memory, String> {
        let parsed = parse(&instruction)?;
        if parsed.objects.is_empty() {
            return Err(format!("no objects in {instruction:?}"));
        }
        // Forced by honest perception (not a refinement): objects inside a closed container are
        // not reported until a camera sees them, so only the destination (a fixture, in view from
        // the start) is required here; the objects' positions are bound when first seen (update).
        for name in [&parsed.to] {
            if obs.keypoint(name).is_none() {
                return Err(format!("perception grounds no {name:?}"));
            }
        }
        let mut plan = Vec::new();
        for object in &parsed.objects {
            plan.push(
                skill_stage(&Skill::Pick {
                    object: object.clone(),
                })
                .build(),
            );
            plan.push(
                skill_stage(&Skill::PlaceIn {
                    object: object.clone(),
                    container: parsed.to.clone(),
                })
                .build(),
            );
        }
        let mut memory = Memory::new(plan);
        memory.bind_number("objects", parsed.objects.len() as f64);
        memory.bind_text("destination", &parsed.to);
        if let Some(from) = &parsed.from {
            memory.bind_text("source", from);
        }
        memory.set_latch("ordered", parsed.ordered);
        for object in &parsed.objects {
            memory.remember_position(&obs, object);
            memory.set_latch(&format!("done {object}"), false);
        }
        Ok(memory)
    }

    fn select(memory: &Memory, obs: Observation, _instruction: &str) -> Result<Constraint, String> {
        let target = match memory.skill() {
            Some(Skill::Pick { object }) => memory.locate(&obs, &object),
            Some(Skill::PlaceIn { container, .. }) => memory.locate(&obs, &container),
            _ => None,
        };
        Ok(target.map_or_else(Constraint::none, |p| reach_above(p, ABOVE_M).into()))
    }

    fn verify(memory: &Memory, evidence: Evidence) -> Result<Judgment, String> {
        Ok(match memory.skill() {
            Some(Skill::Pick { object }) => {
                let rule = memory.seen(&object).is_some_and(|rest| {
                    holding(&evidence, &object, &rest, LIFTED_M, GRASP_RADIUS_M)
                });
                judge_rule(rule, &evidence, &format!("holding the {object}"))
            }
            Some(Skill::PlaceIn { object, container }) => {
                let rule = evidence.keypoint(&container).is_some_and(|c| {
                    released_in(&evidence, &object, &c.position, CONTAINER_HALF_M)
                });
                judge_rule(
                    rule,
                    &evidence,
                    &format!("the {object} let go over the {container}"),
                )
            }
            Some(_) => judge_rule(false, &evidence, "a stage this program does not know"),
            None => judge_rule(true, &evidence, "plan complete"),
        })
    }

    fn update(memory: &mut Memory, event: bool, obs: Observation) -> Result<(), String> {
        // Forced by honest perception: bind an object's position when it is first seen (init
        // could not, it was hidden), as init did for every object before.
        let objects: Vec<String> = memory
            .plan()
            .iter()
            .filter_map(|s| Skill::parse(&s.name).object().map(str::to_string))
            .collect();
        for object in objects {
            if memory.seen(&object).is_none() {
                memory.remember_position(&obs, &object);
            }
        }
        if event {
            if let Some(Skill::PlaceIn { object, .. }) = memory.skill() {
                memory.set_latch(&format!("done {object}"), true);
                info(&format!("{object} transferred"));
            }
            memory.advance();
        }
        Ok(())
    }
}

export_program!(Transfer);
