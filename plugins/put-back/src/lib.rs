//! # Put back: return a block to the pad it was taken from
//!
//! The memory program for the real-robot task "pick up the block, put it in the tray, then put it
//! back where it was". Once the block is in the tray the three pads look alike, so the program
//! remembers, before the block moves, the pad it stands on (`origin`, e.g. "pad 2") and where it
//! stood there (`origin position`): while the block rests on its pad its sightings are averaged,
//! and the pick's verification freezes them. The last stage steers back there.
//!
//! Perception reports an item only once seen: the block, the pads and the tray are in view from
//! the start, but `init` requires none of them; the pad is chosen as soon as the block and a pad
//! under it are reported, and no keypoint is named before perception reports it.
//!
//! Refined from the first draft (plugins/drafts/put-back):
//! - once the block is in the gripper a pick stage stops steering;
//! - the block let go outside the tray, or well away from its pad, sends the plan back to the
//!   pick stage before (with where it landed remembered);
//! - positions are averages over noisy sightings, and the origin is where the block rested when it
//!   was picked;
//! - once over the block a pick stage steers down to the grasp pose instead of holding a target
//!   4 cm above it (which pulled the arm out of its own descent): `approach`, P(0) -> P on
//!   development seeds 10000.. and 20000.. in plugins/README.md;
//! - a pick's VLM "holding" counts only while perception does not see the object
//!   (`judge_unless_seen`): where the detector sees it, the keypoint rule already judges held and
//!   lifted, and the simulated VLM's streaks of confident errors had advanced picks that never
//!   happened.
//!
//! Every threshold is the program's own knowledge of the SO-101 and of the task, each with its
//! reason; none is read from the simulator.

use hymes_sdk::*;

struct PutBack;

/// Steering target height above a keypoint, metres: the approach height the arena policy was
/// demonstrated (it descends and grasps on its own as the guidance fades near the target).
const ABOVE_M: f64 = 0.04;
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
/// Released in the tray: the block within this distance of the tray's centre along x and y,
/// metres (a tray some 8 cm across).
const TRAY_HALF_M: f64 = 0.035;
/// Back on its pad: the block's centre within this distance of where it stood, metres (about half
/// the 3 cm block's width: it covers the same spot).
const PAD_RADIUS_M: f64 = 0.018;
/// A resting block's keypoint is at most this far above where it stood, metres (perception noise;
/// a held block is well above).
const RESTING_RISE_M: f64 = 0.015;
/// The block stands on the pad whose centre is within this distance of it, metres: the block
/// covers the middle of a pad a few cm wide, and the pads stand about 10 cm apart.
const ON_PAD_M: f64 = 0.03;
/// Let go further than this from the tray's centre, the block has missed it, metres.
const MISSED_TRAY_M: f64 = 0.055;
/// Let go further than this from the pad, the block must be put back again, metres.
const MISSED_PAD_M: f64 = 0.035;
/// A resting block seen further than this from its averaged position has been moved, metres.
const MOVED_M: f64 = 0.025;

/// The block the instruction means: one it names, else the only keypoint called "... block" that
/// perception reports (`None` while there is none yet).
fn the_block(instruction: &str, obs: &Observation) -> Result<Option<String>, String> {
    let blocks: Vec<&str> = obs.names().filter(|n| n.ends_with("block")).collect();
    if let Some(named) = mentions(instruction, blocks.iter().copied())
        .into_iter()
        .next()
    {
        return Ok(Some(named));
    }
    match blocks.as_slice() {
        [one] => Ok(Some(one.to_string())),
        [] => Ok(None),
        many => Err(format!("which block? the scene has {}", many.join(", "))),
    }
}

/// The placeholder stage until the block was seen.
const FIND: &str = "find the block";

fn plan_for(block: &str, tray: &str) -> Vec<Stage> {
    [
        Skill::Pick {
            object: block.to_string(),
        },
        Skill::PlaceIn {
            object: block.to_string(),
            container: tray.to_string(),
        },
        Skill::PickAgain {
            object: block.to_string(),
        },
        // The pad is named once known; "its pad" until then.
        Skill::PutBack {
            object: block.to_string(),
            place: "its pad".to_string(),
        },
    ]
    .iter()
    .map(|s| skill_stage(s).build())
    .collect()
}

/// The VLM's "done" counts only at this confidence or more, the program's choice: the simulated
/// VLM (like a real one) answers about what it cannot see with a low-confidence guess.
const MIN_VLM_CONFIDENCE: f32 = 0.5;

/// d_r = the program's rule OR a confident VLM verdict.
fn judged(rule: bool, evidence: &Evidence, what: &str) -> Judgment {
    judge_confident(rule, evidence, what, MIN_VLM_CONFIDENCE)
}

impl Program for PutBack {
    fn init(instruction: String, obs: Observation) -> Result<Memory, String> {
        let text = instruction.trim().trim_end_matches('.');
        let tray = between(text, " in the ", ",")
            .or_else(|| after(text, " in the "))
            .map(strip_article)
            .ok_or_else(|| format!("no \"in the ...\" container in {instruction:?}"))?
            .to_string();
        // No sub-instruction while searching (no demonstration is labelled so): the policy gets
        // the task instruction.
        let mut memory = Memory::new([stage(FIND, "").build()]);
        memory.bind_text("tray", &tray);
        memory.bind_text("instruction", text);
        PutBack::observe(&mut memory, &obs)?;
        PutBack::declare(&mut memory);
        Ok(memory)
    }

    fn select(memory: &Memory, obs: Observation, _instruction: &str) -> Result<Constraint, String> {
        let ee = &obs.proprio.ee_position;
        let target = match memory.skill() {
            // In the gripper: the policy lifts on its own.
            Some(Skill::Pick { object } | Skill::PickAgain { object })
                if obs.gripping(&object, GRASP_RADIUS_M) =>
            {
                None
            }
            // Down to the grasp once over the block.
            Some(Skill::Pick { object } | Skill::PickAgain { object }) => memory
                .resting_or_located(&obs, &object)
                .map(|p| approach(ee, p, ABOVE_M, GRASP_AT_M, PICK_OVER_M)),
            Some(Skill::PlaceIn { container, .. }) => memory
                .fixture(&obs, &container)
                .map(|p| reach_above(p, ABOVE_M)),
            Some(Skill::PutBack { .. }) => memory
                .point("origin position")
                .map(|p| reach_above(p, ABOVE_M)),
            _ => None,
        };
        Ok(target.map_or_else(Constraint::none, Constraint::from))
    }

    fn verify(memory: &Memory, evidence: Evidence) -> Result<Judgment, String> {
        Ok(match memory.skill() {
            Some(Skill::Pick { object } | Skill::PickAgain { object }) => {
                let rule = memory.seen(&object).is_some_and(|rest| {
                    holding(&evidence, &object, &rest, LIFTED_M, GRASP_RADIUS_M)
                });
                judge_unless_seen(
                    rule,
                    &evidence,
                    &format!("holding the {object}"),
                    MIN_VLM_CONFIDENCE,
                    &object,
                )
            }
            Some(Skill::PlaceIn { object, container }) => {
                let tray = memory
                    .point(&format!("{FIXTURE_PREFIX}{container}"))
                    .or_else(|| evidence.keypoint(&container).map(|k| k.position));
                let rule = tray.is_some_and(|c| released_in(&evidence, &object, &c, TRAY_HALF_M));
                judged(
                    rule,
                    &evidence,
                    &format!("the {object} let go in the {container}"),
                )
            }
            Some(Skill::PutBack { object, place }) => {
                let rule = memory.point("origin position").is_some_and(|origin| {
                    resting_near(&evidence, &object, &origin, PAD_RADIUS_M, RESTING_RISE_M)
                });
                judged(rule, &evidence, &format!("the {object} back on {place}"))
            }
            Some(_) => Judgment {
                done: false,
                proprio: false,
                reason: "the block not found yet".into(),
            },
            None => judged(true, &evidence, "plan complete"),
        })
    }

    fn update(memory: &mut Memory, event: bool, obs: Observation) -> Result<(), String> {
        PutBack::observe(memory, &obs)?;
        let placement = match memory.skill() {
            Some(Skill::PlaceIn { object, container }) => memory
                .fixture(&obs, &container)
                .map(|c| (object, c, MISSED_TRAY_M)),
            Some(Skill::PutBack { object, .. }) => memory
                .point("origin position")
                .map(|o| (object, o, MISSED_PAD_M)),
            _ => None,
        };
        if event {
            // The first pick is verified: where the block stood is the origin, frozen now.
            if let Some(Skill::Pick { object }) = memory.skill()
                && let Some(at) = memory.seen(&object)
            {
                memory.bind_point("origin position", at);
                memory.set_latch("origin frozen", true);
            }
            memory.advance();
        } else if let Some((object, place, missed)) = placement
            && let_go_elsewhere(&obs, &object, &place, missed, GRASP_RADIUS_M)
            && memory.repick(&object)
        {
            warn(&format!(
                "the {object} was let go in the wrong place: pick it again"
            ));
        }
        PutBack::declare(memory);
        Ok(())
    }
}

impl PutBack {
    /// Declare each stage's rule (`verify.rule`) from what the memory knows, so the host's
    /// one-source judgments (PACE's ablation arms) judge the same checks as `verify` where the
    /// check vocabulary can say them. A stage gets its rule once what it names is seen.
    /// - pick and pick again: [`holding_rule`], once the block is seen;
    /// - place in the tray: [`released_at_rule`] at the tray's keypoint, once it is seen;
    /// - put back: [`released_at_rule`] at the pad's keypoint when the block stood on that
    ///   (seen) pad, else the let-go alone (the remembered `origin position` is perception's).
    fn declare(memory: &mut Memory) {
        memory.declare_rules(|memory, skill| match skill {
            Skill::Pick { object } | Skill::PickAgain { object } => memory.seen(object).map(|_| {
                holding_rule(
                    object,
                    memory.jaw_shut_at().as_ref(),
                    LIFTED_M,
                    GRASP_RADIUS_M,
                )
            }),
            Skill::PlaceIn { container, .. } => memory
                .point(&format!("{FIXTURE_PREFIX}{container}"))
                .map(|_| released_at_rule(Some(container), ABOVE_M, TRAY_HALF_M)),
            Skill::PutBack { place, .. } => memory.point("origin position").map(|_| {
                let pad = (memory.text("origin") == Some(place.as_str())
                    && memory.point(&format!("{FIXTURE_PREFIX}{place}")).is_some())
                .then_some(place.as_str());
                released_at_rule(pad, ABOVE_M, PAD_RADIUS_M)
            }),
            _ => None,
        });
    }

    /// Fold this observation into what the memory knows: bind the block when first reported
    /// (building the plan), the pad it stands on and where, until it is picked, the tray's and
    /// the pads' averaged positions, and where the block rests.
    fn observe(memory: &mut Memory, obs: &Observation) -> Result<(), String> {
        memory.track_grasp(obs);
        let tray = memory.text("tray").unwrap_or_default().to_string();
        if memory.text("block").is_none() {
            let instruction = memory.text("instruction").unwrap_or_default().to_string();
            if let Some(block) = the_block(&instruction, obs)? {
                memory.bind_text("block", &block);
                *memory.plan_mut() = plan_for(&block, &tray);
                memory.set_active(0);
            }
        }
        memory.track_fixture(obs, &tray);
        let pads: Vec<String> = obs
            .names()
            .filter(|n| n.starts_with("pad"))
            .map(str::to_string)
            .collect();
        for pad in &pads {
            memory.track_fixture(obs, pad);
        }
        let Some(block) = memory.text("block").map(str::to_string) else {
            return Ok(());
        };
        let rest = memory.track_resting(obs, &block, GRASP_RADIUS_M, MOVED_M);
        if !memory.latch("origin frozen")
            && let Some(rest) = rest
        {
            memory.bind_point("origin position", rest);
            let pad = pads
                .iter()
                .filter_map(|p| Some((p, memory.fixture(obs, p)?.distance_xy(&rest))))
                .filter(|(_, d)| *d <= ON_PAD_M)
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(p, _)| p.clone());
            if let Some(pad) = pad
                && memory.text("origin") != Some(pad.as_str())
            {
                memory.bind_text("origin", &pad);
                // Name the last stage after the pad (the stage names of the task's grammar).
                let last = memory.plan().len().saturating_sub(1);
                if let Some(stage) = memory.plan_mut().get_mut(last)
                    && let Skill::PutBack { object, .. } = Skill::parse(&stage.name)
                {
                    *stage = skill_stage(&Skill::PutBack { object, place: pad }).build();
                }
            }
        }
        Ok(())
    }
}

export_program!(PutBack);
