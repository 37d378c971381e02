//! # Microwave: put one object inside, another where the first one was
//!
//! The memory program for the arena's occlusion tasks: "open the microwave, put the cookies inside,
//! put the chocolate pudding where the cookies was, then close the microwave".
//!
//! What must be remembered: where the first object stood. Once it is inside the microwave nothing
//! in the scene shows that spot, so `init` binds the first object's position (`origin`) and the
//! second placement steers there. The door is judged by how far its handle has moved from where it
//! was shut (`door shut at`, bound at init).
//!
//! Refined from the first draft (plugins/drafts/microwave):
//! - once an object is in the gripper its pick stage stops steering;
//! - an object let go outside the microwave, or well away from the remembered spot, sends the plan
//!   back to its pick stage (with where it landed remembered).

use hymes_sdk::*;

struct Microwave;

const ABOVE_M: f64 = 0.04;
const GRASP_RADIUS_M: f64 = 0.035;
const LIFTED_M: f64 = 0.02;
const CONTAINER_HALF_M: f64 = 0.045;
/// The second object counts as placed within this distance of the origin, metres (the arena
/// accepts 3 cm).
const ORIGIN_RADIUS_M: f64 = 0.025;
/// A resting object's keypoint is at most this far above the origin's, metres.
const RESTING_RISE_M: f64 = 0.015;
/// The door counts as open once its handle moved this far from shut (80 % of 8 cm), metres.
const OPENED_M: f64 = 0.066;
/// The door counts as shut within this distance of where it was shut, metres.
const SHUT_M: f64 = 0.006;
/// Let go further than this from the microwave's centre, an object has missed it, metres.
const MISSED_CONTAINER_M: f64 = 0.065;
/// Let go further than this from the origin, the second object must be placed again, metres.
const MISSED_ORIGIN_M: f64 = 0.04;

struct Parsed {
    container: String,
    first: String,
    second: String,
}

fn parse(instruction: &str) -> Result<Parsed, String> {
    let text = instruction.trim().trim_end_matches('.');
    let container = between(text, "open ", ",").map(strip_article);
    let first = between(text, ", put ", " inside").map(strip_article);
    let second = between(text, " inside, put ", " where ").map(strip_article);
    match (container, first, second) {
        (Some(container), Some(first), Some(second)) => Ok(Parsed {
            container: container.into(),
            first: first.into(),
            second: second.into(),
        }),
        _ => Err(format!(
            "not a microwave instruction: {instruction:?} (expected \"open the X, put the A inside, put the B where the A was, then close the X\")"
        )),
    }
}

/// The door handle of `container`: the keypoint named "<container> door".
fn door_of(container: &str) -> String {
    format!("{container} door")
}

fn door_travel(memory: &Memory, keypoints: &[Keypoint]) -> Option<f64> {
    let door = memory.text("door")?;
    let shut = memory.point("door shut at")?;
    keypoint(keypoints, door).map(|k| k.position.distance(&shut))
}

impl Program for Microwave {
    fn init(instruction: String, obs: Observation) -> Result<Memory, String> {
        let p = parse(&instruction)?;
        let door = door_of(&p.container);
        for name in [&p.container, &p.first, &p.second, &door] {
            if obs.keypoint(name).is_none() {
                return Err(format!("perception grounds no {name:?}"));
            }
        }
        let plan = [
            Skill::Open {
                thing: p.container.clone(),
            },
            Skill::Pick {
                object: p.first.clone(),
            },
            Skill::PlaceIn {
                object: p.first.clone(),
                container: p.container.clone(),
            },
            Skill::Pick {
                object: p.second.clone(),
            },
            Skill::PlaceWhere {
                object: p.second.clone(),
                other: p.first.clone(),
            },
            Skill::Close {
                thing: p.container.clone(),
            },
        ]
        .iter()
        .map(|s| skill_stage(s).build())
        .collect::<Vec<_>>();
        let mut memory = Memory::new(plan);
        let origin = memory
            .remember_position(&obs, &p.first)
            .ok_or("the first object has no position")?;
        memory.bind_point("origin", origin);
        memory.remember_position(&obs, &p.second);
        memory.bind_text("door", &door);
        if let Some(shut) = obs.position(&door) {
            memory.bind_point("door shut at", shut);
        }
        Ok(memory)
    }

    fn select(memory: &Memory, obs: Observation, _instruction: &str) -> Result<Constraint, String> {
        let target = match memory.skill() {
            // In the gripper: the policy lifts on its own.
            Some(Skill::Pick { object }) if obs.gripping(&object, GRASP_RADIUS_M) => None,
            Some(Skill::Pick { object }) => memory.locate(&obs, &object),
            Some(Skill::PlaceIn { container, .. }) => memory.locate(&obs, &container),
            Some(Skill::PlaceWhere { .. }) => memory.point("origin"),
            // Opening and closing are not aliased: the policy does them on its own.
            _ => None,
        };
        Ok(target.map_or_else(Constraint::none, |p| reach_above(p, ABOVE_M).into()))
    }

    fn verify(memory: &Memory, evidence: Evidence) -> Result<Judgment, String> {
        let released = evidence
            .latest()
            .is_some_and(|p| p.gripper >= GRIPPER_RELEASED);
        Ok(match memory.skill() {
            Some(Skill::Open { thing }) => {
                let rule = released
                    && door_travel(memory, &evidence.keypoints).is_some_and(|d| d >= OPENED_M);
                judge_rule(
                    rule,
                    &evidence,
                    &format!("the {thing} door open and let go"),
                )
            }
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
                    &format!("the {object} let go in the {container}"),
                )
            }
            Some(Skill::PlaceWhere { object, other }) => {
                let rule = memory.point("origin").is_some_and(|origin| {
                    resting_near(&evidence, &object, &origin, ORIGIN_RADIUS_M, RESTING_RISE_M)
                });
                judge_rule(
                    rule,
                    &evidence,
                    &format!("the {object} resting where the {other} was"),
                )
            }
            Some(Skill::Close { thing }) => {
                let rule = door_travel(memory, &evidence.keypoints).is_some_and(|d| d <= SHUT_M);
                judge_rule(rule, &evidence, &format!("the {thing} door shut"))
            }
            Some(_) => judge_rule(false, &evidence, "a stage this program does not know"),
            None => judge_rule(true, &evidence, "plan complete"),
        })
    }

    fn update(memory: &mut Memory, event: bool, obs: Observation) -> Result<(), String> {
        if event {
            memory.advance();
        } else if let Some((object, place, missed)) = Microwave::placement(memory, &obs)
            && let_go_elsewhere(&obs, &object, &place, missed, GRASP_RADIUS_M)
            && memory.repick(&object)
        {
            warn(&format!(
                "the {object} was let go in the wrong place: pick it again"
            ));
            memory.remember_landing(&obs, &object);
        }
        Ok(())
    }
}

impl Microwave {
    /// Where the active place stage should have put its object, and how far off counts as missed.
    fn placement(memory: &Memory, obs: &Observation) -> Option<(String, Vec3, f64)> {
        match memory.skill()? {
            Skill::PlaceIn { object, container } => {
                Some((object, obs.position(&container)?, MISSED_CONTAINER_M))
            }
            Skill::PlaceWhere { object, .. } => {
                Some((object, memory.point("origin")?, MISSED_ORIGIN_M))
            }
            _ => None,
        }
    }
}

export_program!(Microwave);
