//! # Put back: return a block to the pad it was taken from
//!
//! The memory program for the real-robot task "pick up the block, put it in the tray, then put it
//! back where it was". Once the block is in the tray the three pads look alike; `init` binds the
//! pad the block stands on (`origin`, e.g. "pad 2") and the block's position there (`origin
//! position`), and the last stage steers back to it.

use hymes_sdk::*;

struct PutBack;

const ABOVE_M: f64 = 0.04;
const GRASP_RADIUS_M: f64 = 0.035;
const LIFTED_M: f64 = 0.02;
/// The tray's footprint half extent used to judge a release into it, metres (the tray's is 4 cm).
const TRAY_HALF_M: f64 = 0.035;
/// Back on the pad within this distance, metres (the arena accepts 2 cm).
const PAD_RADIUS_M: f64 = 0.018;
const RESTING_RISE_M: f64 = 0.01;
/// A pad further than this from the block is not the one it stands on, metres.
const ON_PAD_M: f64 = 0.03;

/// The block the instruction means: one it names, else the only keypoint called "... block".
fn the_block(instruction: &str, obs: &Observation) -> Result<String, String> {
    let blocks: Vec<&str> = obs.names().filter(|n| n.ends_with("block")).collect();
    if let Some(named) = mentions(instruction, blocks.iter().copied())
        .into_iter()
        .next()
    {
        return Ok(named);
    }
    match blocks.as_slice() {
        [one] => Ok(one.to_string()),
        [] => Err("no block in the scene".into()),
        many => Err(format!("which block? the scene has {}", many.join(", "))),
    }
}

impl Program for PutBack {
    fn init(instruction: String, obs: Observation) -> Result<Memory, String> {
        let text = instruction.trim().trim_end_matches('.');
        let block = the_block(text, &obs)?;
        let tray = between(text, " in the ", ",")
            .or_else(|| after(text, " in the "))
            .map(strip_article)
            .ok_or_else(|| format!("no \"in the ...\" container in {instruction:?}"))?
            .to_string();
        if obs.keypoint(&tray).is_none() {
            return Err(format!("perception grounds no {tray:?}"));
        }
        let start = obs.position(&block).ok_or("the block has no position")?;
        let pad = nearest(&obs.keypoints, &start, |k| k.name.starts_with("pad"))
            .filter(|k| k.position.distance_xy(&start) <= ON_PAD_M)
            .map(|k| k.name.to_string())
            .ok_or("the block stands on no pad")?;
        let plan = [
            Skill::Pick {
                object: block.clone(),
            },
            Skill::PlaceIn {
                object: block.clone(),
                container: tray.clone(),
            },
            Skill::PickAgain {
                object: block.clone(),
            },
            Skill::PutBack {
                object: block.clone(),
                place: pad.clone(),
            },
        ]
        .iter()
        .map(|s| skill_stage(s).build())
        .collect::<Vec<_>>();
        let mut memory = Memory::new(plan);
        memory.bind_text("origin", &pad);
        memory.bind_point("origin position", start);
        memory.remember_position(&obs, &block);
        Ok(memory)
    }

    fn select(memory: &Memory, obs: Observation, _instruction: &str) -> Result<Constraint, String> {
        let target = match memory.skill() {
            Some(Skill::Pick { object } | Skill::PickAgain { object }) => {
                memory.locate(&obs, &object)
            }
            Some(Skill::PlaceIn { container, .. }) => memory.locate(&obs, &container),
            Some(Skill::PutBack { .. }) => memory.point("origin position"),
            _ => None,
        };
        Ok(target.map_or_else(Constraint::none, |p| reach_above(p, ABOVE_M).into()))
    }

    fn verify(memory: &Memory, evidence: Evidence) -> Result<Judgment, String> {
        Ok(match memory.skill() {
            Some(Skill::Pick { object } | Skill::PickAgain { object }) => {
                let rule = memory.seen(&object).is_some_and(|rest| {
                    holding(&evidence, &object, &rest, LIFTED_M, GRASP_RADIUS_M)
                });
                judge_rule(rule, &evidence, &format!("holding the {object}"))
            }
            Some(Skill::PlaceIn { object, container }) => {
                let rule = evidence
                    .keypoint(&container)
                    .is_some_and(|c| released_in(&evidence, &object, &c.position, TRAY_HALF_M));
                judge_rule(
                    rule,
                    &evidence,
                    &format!("the {object} let go in the {container}"),
                )
            }
            Some(Skill::PutBack { object, place }) => {
                let rule = memory.point("origin position").is_some_and(|origin| {
                    resting_near(&evidence, &object, &origin, PAD_RADIUS_M, RESTING_RISE_M)
                });
                judge_rule(rule, &evidence, &format!("the {object} back on {place}"))
            }
            Some(_) => judge_rule(false, &evidence, "a stage this program does not know"),
            None => judge_rule(true, &evidence, "plan complete"),
        })
    }

    fn update(memory: &mut Memory, event: bool, obs: Observation) -> Result<(), String> {
        if event {
            memory.advance();
            // The second pick starts from the tray: remember where the block lies there.
            if let Some(Skill::PickAgain { object }) = memory.skill()
                && obs.sees(&object)
            {
                memory.remember_position(&obs, &object);
            }
        }
        Ok(())
    }
}

export_program!(PutBack);
