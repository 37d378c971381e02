//! # Observe and pick: pick up the block of the colour a card showed
//!
//! The memory program for the real-robot task "look at the card, then pick up the block of the
//! colour it shows". The card is on the table for the first steps only; the program reads its
//! colour (`cue`, at `init` or as soon as perception reads the card) and binds the block it names
//! (`target`) once perception reports a block of that colour. It remembers where that block rests
//! (`seen <block>`, averaged over its sightings) and, when the pick is verified, where it was
//! picked from (`picked at`), which the lift stage steers above: the policy alone cannot tell the
//! target from the other blocks once the card is gone.
//!
//! Nothing is required of the first observation but the card: a block not reported yet is bound
//! when it is, and no keypoint is named before perception reports it.
//!
//! Refined from the first draft (plugins/drafts/observe-pick): once the block is in the gripper
//! the pick stage stops steering (the lift stage then steers up); positions are averaged over
//! noisy sightings; the card and the block may be seen after the first step; once over the block
//! the pick stage steers down to the grasp pose instead of holding a target 4 cm above it
//! (`approach`, as the other programs).
//!
//! Every threshold is the program's own knowledge of the SO-101 and of the task, each with its
//! reason; none is read from the simulator.

use hymes_sdk::*;

struct ObservePick;

/// Steering target height above a keypoint, metres: the approach height the arena policy was
/// demonstrated (it descends and grasps on its own as the guidance fades near the target).
const ABOVE_M: f64 = 0.04;
/// The lift stage's target: this far above where the block lay, metres (clear of the other
/// blocks, comfortably inside the SO-101's reach).
const LIFT_ABOVE_M: f64 = 0.12;
/// A held block's centre is this close to the end effector, metres: the SO-101's jaw holds an
/// object's centre within about 2 cm of the tool point, plus perception's few-mm noise.
const GRASP_RADIUS_M: f64 = 0.035;
/// Picked: the block at least this far above where it lay, metres (several times perception's
/// noise).
const LIFTED_M: f64 = 0.03;
/// Picking, the steering target comes down from [`ABOVE_M`] over the block to its centre (where
/// the demonstrations close the jaw) once the end effector is this close to it in the table
/// plane, metres: the SO-101's jaw closes on an object whose centre is within about 2 cm of the
/// tool point, plus some of perception's noise.
const PICK_OVER_M: f64 = 0.03;
/// The grasp pose: this far above the block's keypoint (its centre), metres.
const GRASP_AT_M: f64 = 0.0;
/// Lifted: the block at least this far above where it lay, metres: held up well clear of the
/// table and the other blocks (a block is 3 cm tall), not just off the pad. The plan ends on this
/// stage, so it asks for a clear lift.
const HELD_UP_M: f64 = 0.085;
/// A resting block seen further than this from its averaged position has been moved, metres.
const MOVED_M: f64 = 0.025;

/// The keypoint the cue names: "green" -> "green block" (a name that has the cue as a word, a block
/// preferred), among what perception reports.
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

/// The plan for the target block.
fn plan_for(target: &str) -> Vec<Stage> {
    [
        Skill::Pick {
            object: target.to_string(),
        },
        Skill::Lift {
            object: target.to_string(),
        },
    ]
    .iter()
    .map(|s| skill_stage(s).build())
    .collect()
}

/// The placeholder stage until the card was read and its block seen.
const FIND: &str = "find the block the card shows";

/// The VLM's "done" counts only at this confidence or more, the program's choice: the simulated
/// VLM (like a real one) answers about what it cannot see with a low-confidence guess.
const MIN_VLM_CONFIDENCE: f32 = 0.5;

/// d_r = the program's rule OR a confident VLM verdict.
fn judged(rule: bool, evidence: &Evidence, what: &str) -> Judgment {
    judge_confident(rule, evidence, what, MIN_VLM_CONFIDENCE)
}

impl Program for ObservePick {
    fn init(instruction: String, obs: Observation) -> Result<Memory, String> {
        let lower = instruction.to_ascii_lowercase();
        if !(lower.contains("card") && (lower.contains("colour") || lower.contains("color"))) {
            return Err(format!(
                "not an observe-and-pick instruction: {instruction:?} (expected \"... the block of the colour the card shows\")"
            ));
        }
        // No sub-instruction while searching (no demonstration is labelled so): the policy gets
        // the task instruction.
        let mut memory = Memory::new([stage(FIND, "").build()]);
        ObservePick::observe(&mut memory, &obs);
        ObservePick::declare(&mut memory);
        Ok(memory)
    }

    fn select(memory: &Memory, obs: Observation, _instruction: &str) -> Result<Constraint, String> {
        let target = memory.text("target");
        let term = match (memory.skill(), target) {
            (Some(Skill::Pick { object }), _) if obs.gripping(&object, GRASP_RADIUS_M) => None,
            // Down to the grasp once over the block.
            (Some(Skill::Pick { object }), _) => memory.locate(&obs, &object).map(|p| {
                approach(
                    &obs.proprio.ee_position,
                    p,
                    ABOVE_M,
                    GRASP_AT_M,
                    PICK_OVER_M,
                )
            }),
            (Some(Skill::Lift { .. }), Some(t)) => memory
                .point("picked at")
                .or_else(|| memory.seen(t))
                .map(|p| reach_above(p, LIFT_ABOVE_M)),
            _ => None,
        };
        Ok(term.map_or_else(Constraint::none, Constraint::from))
    }

    fn verify(memory: &Memory, evidence: Evidence) -> Result<Judgment, String> {
        let held = |object: &str, lifted: f64| {
            memory
                .point("picked at")
                .or_else(|| memory.seen(object))
                .is_some_and(|rest| holding(&evidence, object, &rest, lifted, GRASP_RADIUS_M))
        };
        Ok(match memory.skill() {
            Some(Skill::Pick { object }) => judged(
                held(&object, LIFTED_M),
                &evidence,
                &format!("holding the {object}"),
            ),
            Some(Skill::Lift { object }) => judged(
                held(&object, HELD_UP_M),
                &evidence,
                &format!("holding the {object} up"),
            ),
            // Finding is the program's own bookkeeping (update replaces this stage).
            Some(_) => Judgment {
                done: false,
                proprio: false,
                reason: "the card's block not found yet".into(),
            },
            None => judged(true, &evidence, "plan complete"),
        })
    }

    fn update(memory: &mut Memory, event: bool, obs: Observation) -> Result<(), String> {
        ObservePick::observe(memory, &obs);
        if event {
            if let Some(Skill::Pick { object }) = memory.skill()
                && let Some(at) = memory.seen(&object)
            {
                memory.bind_point("picked at", at);
            }
            memory.advance();
        }
        ObservePick::declare(memory);
        Ok(())
    }
}

impl ObservePick {
    /// Declare each stage's rule (`verify.rule`) from what the memory knows, so the host's
    /// one-source judgments (PACE's ablation arms) judge the same checks as `verify` where the
    /// check vocabulary can say them. A stage gets its rule once what it names is seen.
    /// - pick: [`holding_rule`] lifted [`LIFTED_M`], lift: [`holding_rule`] lifted
    ///   [`HELD_UP_M`], both from where the tool was when the jaw shut, once the block is seen;
    /// - finding the card's block: none (the program's own bookkeeping; update replaces it).
    fn declare(memory: &mut Memory) {
        memory.declare_rules(|memory, skill| match skill {
            Skill::Pick { object } => memory
                .point("picked at")
                .or_else(|| memory.seen(object))
                .map(|_| {
                    holding_rule(
                        object,
                        memory.jaw_shut_at().as_ref(),
                        LIFTED_M,
                        GRASP_RADIUS_M,
                    )
                }),
            Skill::Lift { object } => memory
                .point("picked at")
                .or_else(|| memory.seen(object))
                .map(|_| {
                    holding_rule(
                        object,
                        memory.jaw_shut_at().as_ref(),
                        HELD_UP_M,
                        GRASP_RADIUS_M,
                    )
                }),
            _ => None,
        });
    }

    /// Read the card when it shows, bind its block when perception reports one, build the plan
    /// then, and keep where the block rests.
    fn observe(memory: &mut Memory, obs: &Observation) {
        memory.track_grasp(obs);
        if memory.text("cue").is_none()
            && let Some(cue) = obs.cue.as_deref().map(str::trim).filter(|c| !c.is_empty())
        {
            memory.bind_text("cue", cue);
        }
        if memory.text("target").is_none()
            && let Some(cue) = memory.text("cue").map(str::to_string)
            && let Some(block) = block_for(&cue, obs)
        {
            memory.bind_text("target", &block);
            *memory.plan_mut() = plan_for(&block);
            memory.set_active(0);
        }
        if let Some(target) = memory.text("target").map(str::to_string) {
            memory.track_resting(obs, &target, GRASP_RADIUS_M, MOVED_M);
        }
    }
}

export_program!(ObservePick);
