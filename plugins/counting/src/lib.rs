//! # Counting: pour, or press a button, N times
//!
//! The memory program for the arena's counting tasks and the button task:
//!
//! - "pour the tomato sauce over the cookies twice, then put the tomato sauce in the bowl drainer"
//! - "put the butter in the frypan, pour the tomato sauce over it twice, then put the tomato sauce
//!   in the bowl drainer"
//! - "press the button as many times as the card shows" (the count is on a cue card that is gone
//!   after the first steps: `init` reads it and binds it)
//!
//! What must be remembered: how many pours or presses are done (counter `done`; the policy's
//! observation is the same before the first and after the last), and the count itself (binding
//! `pours` or `presses`; `cue` holds the card's text when only the card showed it).
//! Each pour and press is counted once by a re-arming latch: a pour re-arms when the bottle is
//! turned back, a press when the fingertip has lifted.
//!
//! Refined from the first draft (plugins/drafts/counting):
//! - a pour is certified by the program itself before PACE votes on it: `update` counts the
//!   consecutive control steps that end with the bottle tipped over the target (`tipped steps`)
//!   and, at [`POUR_CERTIFIED`] of them (9 arena steps or more; the arena counts a pour after 10),
//!   sets the `poured` latch that `verify` reports until the stage advances. The draft judged each
//!   window on its own with a 3-of-3 vote, so one VLM false positive next to two tipped windows
//!   counted a pour after 8 tipped steps, before the arena had (seen driving the expert: counts 3
//!   and 4). The latch also makes the usual 3-of-5 vote work: its evidence persists;
//! - once an object is in the gripper the pick stage stops steering;
//! - an object let go outside its container sends the plan back to its pick stage.

use hymes_sdk::*;

struct Counting;

/// Steering target height above a keypoint, metres.
const ABOVE_M: f64 = 0.04;
/// Pour pose: this far above the pour target's keypoint, metres.
const POUR_ABOVE_M: f64 = 0.09;
/// A tipped bottle counts as over the target within this distance in the table plane, metres.
const POUR_RADIUS_M: f64 = 0.055;
/// Wrist roll away from the grasp roll that counts as tipped, radians.
const TIPPED_RAD: f64 = 1.0;
/// Wrist roll back within this of the grasp roll re-arms the pour, radians.
const UPRIGHT_RAD: f64 = 0.35;
/// A press: the fingertip this far below the button top, within this radius of it, metres.
const PRESS_DEPTH_M: f64 = 0.01;
const PRESS_RADIUS_M: f64 = 0.02;
/// The fingertip this far above the button top re-arms the press, metres.
const PRESS_REARM_M: f64 = 0.02;
/// After the last press, wait this far above the button, metres.
const RETREAT_M: f64 = 0.10;
const GRASP_RADIUS_M: f64 = 0.035;
const LIFTED_M: f64 = 0.02;
const CONTAINER_HALF_M: f64 = 0.045;
const MAX_COUNT: u32 = 16;
/// Consecutive control steps ending with the bottle tipped over the target that certify a pour.
const POUR_CERTIFIED: i64 = 3;
/// Let go further than this from the container's centre, an object has missed it, metres.
const DROPPED_M: f64 = 0.065;

fn check_count(count: u32) -> Result<u32, String> {
    if count == 0 || count > MAX_COUNT {
        return Err(format!("count {count} is outside 1..={MAX_COUNT}"));
    }
    Ok(count)
}

fn known(obs: &Observation, name: &str) -> Result<String, String> {
    match obs.keypoint(name) {
        Some(_) => Ok(name.to_string()),
        None => Err(format!("perception grounds no {name:?}")),
    }
}

fn pour_plan(instruction: &str, obs: &Observation) -> Result<Memory, String> {
    let text = instruction.trim().trim_end_matches('.');
    // "put the butter in the frypan, " before the pour clause.
    let first = match text.find("pour ") {
        Some(at) if at > 0 => {
            let pre = &text[..at];
            match (between(pre, "put ", " in "), between(pre, " in ", ",")) {
                (Some(object), Some(container)) => Some((
                    known(obs, strip_article(object))?,
                    known(obs, strip_article(container))?,
                )),
                _ => None,
            }
        }
        _ => None,
    };
    let bottle = between(text, "pour ", " over ")
        .map(strip_article)
        .ok_or_else(|| format!("no \"pour ... over\" in {instruction:?}"))?;
    let bottle = known(obs, bottle)?;
    let over_clause = between(text, " over ", ", then")
        .or_else(|| after(text, " over "))
        .unwrap_or_default();
    let count = parse_count(over_clause)
        .or_else(|| obs.cue.as_deref().and_then(parse_count))
        .ok_or_else(|| format!("no pour count in {instruction:?} nor on a cue card"))?;
    let count = check_count(count)?;
    let over = if strip_article(over_clause).starts_with("it") {
        first
            .as_ref()
            .map(|(_, container)| container.clone())
            .ok_or("\"over it\" without a container named before")?
    } else {
        mentions(over_clause, obs.names())
            .into_iter()
            .next()
            .ok_or_else(|| format!("no pour target in {over_clause:?}"))?
    };
    let finally = between(text, "then put ", "")
        .and_then(|rest| after(rest, " in "))
        .map(strip_article)
        .ok_or_else(|| format!("no final \"then put ... in ...\" in {instruction:?}"))?;
    let finally = known(obs, finally)?;

    let mut plan: Vec<Stage> = Vec::new();
    if let Some((object, container)) = &first {
        plan.push(
            skill_stage(&Skill::Pick {
                object: object.clone(),
            })
            .build(),
        );
        plan.push(
            skill_stage(&Skill::PlaceIn {
                object: object.clone(),
                container: container.clone(),
            })
            .build(),
        );
    }
    plan.push(
        skill_stage(&Skill::Pick {
            object: bottle.clone(),
        })
        .build(),
    );
    for n in 1..=count {
        plan.push(skill_stage(&Skill::Pour { n }).build());
    }
    plan.push(
        skill_stage(&Skill::PlaceIn {
            object: bottle.clone(),
            container: finally.clone(),
        })
        .build(),
    );
    let mut memory = Memory::new(plan);
    memory.bind_number("pours", f64::from(count));
    memory.bind_text("bottle", &bottle);
    memory.bind_text("over", &over);
    memory.bind_text("finally", &finally);
    if let Some((object, _)) = &first {
        memory.remember_position(obs, object);
    }
    memory.remember_position(obs, &bottle);
    memory.set_counter("done", 0);
    Ok(memory)
}

fn press_plan(instruction: &str, obs: &Observation) -> Result<Memory, String> {
    let count = parse_count(instruction)
        .or_else(|| obs.cue.as_deref().and_then(parse_count))
        .ok_or_else(|| format!("no count in {instruction:?} nor on a cue card"))?;
    let count = check_count(count)?;
    let button = mentions(instruction, obs.names())
        .into_iter()
        .find(|name| name.contains("button"))
        .map_or_else(|| known(obs, "button"), Ok)?;
    let plan: Vec<Stage> = (1..=count)
        .map(|n| {
            skill_stage(&Skill::Press { n })
                .without_question()
                .vote(1, 1)
                .build()
        })
        .collect();
    let mut memory = Memory::new(plan);
    if let Some(cue) = &obs.cue {
        memory.bind_text("cue", cue.trim());
    }
    memory.bind_number("presses", f64::from(count));
    memory.bind_text("button", &button);
    memory.set_counter("done", 0);
    Ok(memory)
}

/// How many pours or presses the task asks for.
fn repetitions(memory: &Memory) -> f64 {
    memory
        .number("pours")
        .or_else(|| memory.number("presses"))
        .unwrap_or(0.0)
}

/// The pour target's keypoint now.
fn over_point(memory: &Memory, keypoints: &[Keypoint]) -> Option<Vec3> {
    let over = memory.text("over")?;
    keypoint(keypoints, over).map(|k| k.position)
}

fn button_point(memory: &Memory, keypoints: &[Keypoint]) -> Option<Vec3> {
    let button = memory.text("button")?;
    keypoint(keypoints, button).map(|k| k.position)
}

impl Program for Counting {
    fn init(instruction: String, obs: Observation) -> Result<Memory, String> {
        if instruction.to_ascii_lowercase().contains("pour ") {
            pour_plan(&instruction, &obs)
        } else {
            press_plan(&instruction, &obs)
        }
    }

    fn select(memory: &Memory, obs: Observation, _instruction: &str) -> Result<Constraint, String> {
        let term = match memory.skill() {
            // In the gripper: the policy lifts on its own.
            Some(Skill::Pick { object }) if obs.gripping(&object, GRASP_RADIUS_M) => None,
            Some(Skill::Pick { object }) => memory
                .locate(&obs, &object)
                .map(|p| reach_above(p, ABOVE_M)),
            Some(Skill::PlaceIn { container, .. }) => memory
                .locate(&obs, &container)
                .map(|p| reach_above(p, ABOVE_M)),
            Some(Skill::Pour { .. }) => {
                over_point(memory, &obs.keypoints).map(|p| reach_above(p, POUR_ABOVE_M))
            }
            Some(Skill::Press { .. }) => {
                button_point(memory, &obs.keypoints).map(|p| reach_above(p, ABOVE_M))
            }
            // Every press done: hold off above the button so that no extra press happens.
            None => button_point(memory, &obs.keypoints).map(|p| reach_above(p, RETREAT_M)),
            Some(_) => None,
        };
        Ok(term.map_or_else(Constraint::none, Constraint::from))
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
            Some(Skill::Pour { n }) => judge_rule(
                memory.latch("poured"),
                &evidence,
                &format!("pour {n} certified (bottle tipped over the target long enough)"),
            ),
            Some(Skill::Press { n }) => {
                let rule = memory.armed("press")
                    && button_point(memory, &evidence.keypoints)
                        .is_some_and(|top| pressed(&evidence, &top, PRESS_DEPTH_M, PRESS_RADIUS_M));
                judge_rule(rule, &evidence, &format!("button pressed (press {n})"))
            }
            Some(_) => judge_rule(false, &evidence, "a stage this program does not know"),
            None => judge_rule(true, &evidence, "plan complete"),
        })
    }

    fn update(memory: &mut Memory, event: bool, obs: Observation) -> Result<(), String> {
        // Re-arm the latches from what the arm does now.
        let roll = memory.number("grasp roll").unwrap_or(0.0);
        let tilt = (obs.proprio.wrist_roll() - roll).abs();
        memory.rearm_when("pour", tilt < UPRIGHT_RAD);
        if let Some(top) = button_point(memory, &obs.keypoints) {
            memory.rearm_when("press", obs.proprio.ee_position.z > top.z + PRESS_REARM_M);
        }
        let skill = memory.skill();
        // Certify a pour: enough consecutive control steps ending tipped over the target.
        if let Some(Skill::Pour { n }) = &skill {
            let ee = &obs.proprio.ee_position;
            let over_target = over_point(memory, &obs.keypoints)
                .is_some_and(|o| ee.distance_xy(&o) <= POUR_RADIUS_M && ee.z > o.z);
            if tilt > TIPPED_RAD && over_target && memory.armed("pour") {
                if memory.increment("tipped steps") >= POUR_CERTIFIED {
                    memory.set_latch("poured", true);
                    memory.disarm("pour");
                    memory.set_counter("tipped steps", 0);
                    info(&format!("pour {n} certified"));
                }
            } else {
                memory.set_counter("tipped steps", 0);
            }
        }
        if event {
            match &skill {
                Some(Skill::Pick { object }) if memory.text("bottle") == Some(object.as_str()) => {
                    memory.bind_number("grasp roll", obs.proprio.wrist_roll());
                }
                Some(Skill::Pour { .. }) => {
                    let done = memory.increment("done");
                    memory.set_latch("poured", false);
                    memory.disarm("pour");
                    info(&format!("repetition {done} of {}", repetitions(memory)));
                }
                Some(Skill::Press { .. }) => {
                    let done = memory.increment("done");
                    memory.disarm("press");
                    info(&format!("repetition {done} of {}", repetitions(memory)));
                }
                _ => {}
            }
            memory.advance();
        } else if let Some(Skill::PlaceIn { object, container }) = &skill
            && let Some(c) = obs.position(container)
            && let_go_elsewhere(&obs, object, &c, DROPPED_M, GRASP_RADIUS_M)
            && memory.repick(object)
        {
            warn(&format!(
                "the {object} was let go outside the {container}: pick it again"
            ));
            memory.remember_landing(&obs, object);
        }
        Ok(())
    }
}

export_program!(Counting);
