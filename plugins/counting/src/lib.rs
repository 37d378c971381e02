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
//! A finished task is exactly N pours then the bottle in the drainer, or exactly N presses then the
//! arm back at rest: so the plan ends the button task with a "return to rest" stage, and counts each
//! pour and press once.
//!
//! What must be remembered: how many pours or presses are done (counter `done`; the policy's
//! observation is the same before the first and after the last), the count itself (binding
//! `pours` or `presses`; `cue` holds the card's text when only the card showed it), where the arm
//! started (`rest`), and the averaged positions of the button, the pour target and the containers
//! (`at <name>`: perception's positions carry a few millimetres of fresh noise each step, and
//! fixtures do not move). Each pour and press is counted once by a re-arming latch: a pour re-arms
//! when the bottle is turned back, a press when the fingertip has lifted.
//!
//! Nothing here names an item perception has not reported: `init` takes the names from the
//! instruction, and every target is a point from what was seen.
//!
//! Refined from the first draft (plugins/drafts/counting):
//! - a pour is established by the program before PACE votes on it: `update` times how long the
//!   bottle stays tipped over the target at the ends of control steps and, once that is
//!   [`POUR_HELD_S`], sets the `poured` latch that `verify` reports until the stage advances (the
//!   draft judged each window on its own with a 3-of-3 vote, so a VLM false positive next to two
//!   tipped windows counted a pour that had not happened). The latch is persistent evidence, so
//!   the usual 3-of-5 vote works;
//! - the button task ends at rest ("return to rest"), not hovering over the button;
//! - once an object is in the gripper the pick stage stops steering;
//! - an object let go outside its container sends the plan back to its pick stage;
//! - once over the object the pick stage steers down to the grasp pose, brings an arm coming down
//!   beside it back over it at full strength, and keeps the arm off the plan's other object (as
//!   the transfer program); the pour and press stages
//!   stop steering once over the target or the button (a reach 9 cm over the target, or 4 cm over
//!   the button, fought the tilt and the push);
//! - a pour after the first starts with the bottle still tipped, and the policy (demonstrated one
//!   pour) kept it tipped: until it is upright again the stage gives the policy the demonstrated
//!   next step's words (place the bottle in its container), under which it turns the bottle back,
//!   while the steering holds it over the target;
//! - presses past the two the policy was demonstrated are given the first press's words (told
//!   "press 3" after two presses, the policy went to rest). P(0) -> P on development seeds
//!   10000.. and 20000.. in plugins/README.md;
//! - a pick's VLM "holding" counts only while perception does not see the object
//!   (`judge_unless_seen`): where the detector sees it, the keypoint rule already judges held and
//!   lifted, and the simulated VLM's streaks of confident errors had advanced picks that never
//!   happened.
//! - a press is the fingertip 16 mm below the button's sighted top within its 2 cm radius, the
//!   top averaged over every sighting, and the press stage steers the fingertip 2 cm down through
//!   the button once over it and lifts it 4 cm over it after a press: where a button actuates
//!   and re-arms varies from button to button (the bench varies it per episode), so the program
//!   pushes past the deepest actuation point and lifts past the highest re-arming height rather
//!   than judging at one it cannot know (issue 30; it judged at the nominal 1 cm before);
//!
//! Every threshold is the program's own knowledge of the SO-101 and of the task, each with its
//! reason; none is read from the simulator.

use hymes_sdk::*;

struct Counting;

/// Steering target height above a keypoint, metres: the approach height the arena policy was
/// demonstrated (it descends and grasps on its own as the guidance fades near the target).
const ABOVE_M: f64 = 0.04;
/// Pour pose: this far above the pour target's keypoint, metres: a bottle some 8 cm tall held by
/// its middle clears a pan's rim or a plate of cookies with its mouth a few cm above it.
const POUR_ABOVE_M: f64 = 0.09;
/// The policy tips a bottle this much higher than [`POUR_ABOVE_M`], metres, and turns it back
/// upright low (the demonstrated pour is a loop: tip high, sink tipped, turn back low).
const POUR_RISE_M: f64 = 0.03;
/// The pour stage steers an upright bottle up until the end effector is within this of the
/// tipping height, metres.
const POUR_HIGH_SLACK_M: f64 = 0.01;
/// A tipped bottle is over the target when the tool is within this distance of the target's
/// centre in the table plane, metres: the targets (a frypan, a plate of cookies) are about 10 cm
/// across.
const POUR_RADIUS_M: f64 = 0.05;
/// The pour stage stops steering once the end effector is this close to the pour target's
/// centre in the table plane, metres: well inside [`POUR_RADIUS_M`], so the tool's sway as the
/// policy tips the bottle (demonstrated as a wrist roll in place) keeps it over the target.
const POUR_OVER_M: f64 = 0.03;
/// Wrist roll away from the grasp roll that counts as tipped, radians: sauce runs out of a bottle
/// tilted past about 60 degrees from upright.
const TIPPED_RAD: f64 = 1.05;
/// Wrist roll back within this of the grasp roll re-arms the pour, radians (about 11 degrees).
/// How far back a bottle must turn before it stops running differs from bottle to bottle (the
/// bench varies it per episode, EVALUATION.md rule 1), and nothing the robot senses says where it
/// is for this one; but turning it back all the way is safe, and the policy does (it turns the
/// bottle back to the grasp roll): so the program waits for a bottle that is upright by any
/// bottle's standard, well under the 20-25 degrees where some stop running.
const UPRIGHT_RAD: f64 = 0.2;
/// A pour: the bottle held tipped over the target for at least this long, seconds, measured
/// between the ends of control steps (sauce takes a moment to start running: a quarter second
/// tipped pours some; a brush past the tilt does not).
const POUR_HELD_S: f64 = 0.25;
/// A press: the fingertip this far below the button's sighted top, metres. Where a push button
/// actuates differs from button to button (the bench varies it per episode, EVALUATION.md rule
/// 1: 7-13 mm down a travel that re-arms 14-26 mm over the top) and nothing the robot senses
/// tells this one's; a press the program misses makes the policy press once more, one it counts
/// that did not register ends the task one short. So the program does not judge at an
/// actuation point it cannot know: it pushes past the deepest one ([`PRESS_PUSH_M`]) and counts
/// a push that went past it with a few mm to spare for the perceived top (averaged over every
/// sighting, [`BUTTON_SIGHTINGS`]). Pushing 2 cm down is the demonstrated press and safe.
const PRESS_PAST_M: f64 = 0.016;
/// Over the button and armed, the press stage steers the fingertip to this far below the
/// button's sighted top, metres: the demonstrated press (2 cm down), past any button's actuation
/// point, so that every push the program counts registered.
const PRESS_PUSH_M: f64 = 0.02;
/// ... within this distance of its centre in the table plane, metres: the button's radius (it is
/// 4 cm across); a fingertip past its edge does not push it. Its centre is averaged over every
/// sighting ([`BUTTON_SIGHTINGS`]), so no margin for perception's noise is added (22 mm counted
/// pushes beside the button).
const PRESS_RADIUS_M: f64 = 0.020;
/// The button's position (its top, as perception reports it) is the mean of up to this many
/// sightings (the SDK's fixtures stop at [`FIXTURE_SAMPLES`], about 1 mm): a press is judged by the
/// millimetre, in depth against the perceived top and near the button's edge, and the mean of n sightings of perception's ~5 mm noise per axis is off by
/// about 5 mm / sqrt(n), so the button, which never moves and is in view all episode, is averaged
/// over every sighting (0.5 mm after 100 control steps, 0.34 mm after a four-press episode's 220).
const BUTTON_SIGHTINGS: i64 = i64::MAX;
/// The press stage steers down through the button ([`PRESS_PUSH_M`]) once the fingertip is this
/// close to the button's centre in the table plane, metres: inside [`PRESS_RADIUS_M`] with room
/// for the few mm the finger sways as it goes down (the push is demonstrated straight down from
/// 5 cm above).
const PRESS_OVER_M: f64 = 0.015;
/// Presses in a row the arena policy was demonstrated (host/policy/assets/arena-policy/README.md:
/// its demonstrations press once or twice).
const DEMONSTRATED_PRESSES: u32 = 2;
/// The fingertip this far above the button's sighted top re-arms the press, metres: past the
/// highest re-arming height of the buttons the bench varies (26 mm) with perception's noise to
/// spare; after a press the stage steers the fingertip up to [`PRESS_LIFT_M`] first.
const PRESS_REARM_M: f64 = 0.03;
/// After a press, until the press re-arms, the stage steers the fingertip to this far above the
/// button's top, metres (over [`PRESS_REARM_M`], under the demonstrated 5 cm hover).
const PRESS_LIFT_M: f64 = 0.04;
/// Returning to rest, the fingertip is kept this far above the button's top, metres (twice the
/// re-arming height: well clear of another press).
const CLEAR_OF_BUTTON_M: f64 = 0.05;
/// At rest: every sample of the window within this distance of where the arm started, metres (the
/// arm starts each episode at its resting pose; its encoders place the tool to a few mm).
const REST_RADIUS_M: f64 = 0.02;
/// A held object's centre is this close to the end effector, metres: the SO-101's jaw holds an
/// object's centre within about 2 cm of the tool point, plus perception's few-mm noise.
const GRASP_RADIUS_M: f64 = 0.035;
/// A held object has come up at least this far from where it lay, metres: several times
/// perception's ~5 mm noise, well under a lift.
const LIFTED_M: f64 = 0.03;
/// Picking, the steering target comes down from [`ABOVE_M`] over the object to its centre (where
/// the demonstrations close the jaw) once the end effector is this close to it in the table
/// plane, metres: the SO-101's jaw closes on an object whose centre is within about 2 cm of the
/// tool point, plus some of perception's noise.
const PICK_OVER_M: f64 = 0.03;
/// The grasp pose: this far above the object's keypoint (its centre), metres.
const GRASP_AT_M: f64 = 0.0;
/// The weights of the reach to the grasp pose and of the approach while the end effector comes
/// down beside the object (the approach's own is 1): as in the transfer program (chosen there on
/// development seeds), the heavier term brings eq. 9's faded guidance back to full strength when
/// the policy descends a few centimetres beside the bottle. A heavy grasp term (20, without the
/// guard) left most bottle picks a few cm off; with the guard too it lost every episode.
const GRASP_WEIGHT: f64 = 1.0;
const LOW_WEIGHT: f64 = 20.0;
/// Picking, the end effector is kept this far from the centre of the plan's other object, metres
/// (about half an object's width), with this weight (entering it dominates the residual).
const AVOID_M: f64 = 0.03;
const AVOID_WEIGHT: f64 = 100.0;
/// A released object is in a container when its keypoint is this close to the opening's centre
/// along x and y, metres: the frypan and the drainer are about 10 cm across.
const CONTAINER_HALF_M: f64 = 0.04;
/// Let go further than this from the container's centre, an object has missed it, metres.
const DROPPED_M: f64 = 0.065;
/// A resting object seen further than this from its averaged position has been moved, metres.
const MOVED_M: f64 = 0.025;
const MAX_COUNT: u32 = 16;
/// The placeholder stage while no count is known yet (no count in the instruction, no card seen).
const READ_CARD: &str = "read the card";

fn check_count(count: u32) -> Result<u32, String> {
    if count == 0 || count > MAX_COUNT {
        return Err(format!("count {count} is outside 1..={MAX_COUNT}"));
    }
    Ok(count)
}

/// The item an instruction phrase names: the longest keypoint name it mentions (perception may
/// already report it), else the phrase itself without its article.
fn named(phrase: &str, obs: &Observation) -> String {
    mentions(phrase, obs.names())
        .into_iter()
        .max_by_key(String::len)
        .unwrap_or_else(|| strip_article(phrase).to_string())
}

/// The pour target in "over the cookies twice": the phrase without its count.
fn target_phrase(clause: &str) -> String {
    let words: Vec<&str> = clause
        .split_whitespace()
        .take_while(|w| parse_count(w).is_none() && *w != "times")
        .collect();
    strip_article(&words.join(" ")).to_string()
}

fn pour_plan(instruction: &str, obs: &Observation) -> Result<Memory, String> {
    let text = instruction.trim().trim_end_matches('.');
    // "put the butter in the frypan, " before the pour clause.
    let first = match text.find("pour ") {
        Some(at) if at > 0 => {
            let pre = &text[..at];
            match (between(pre, "put ", " in "), between(pre, " in ", ",")) {
                (Some(object), Some(container)) => {
                    Some((named(object, obs), named(container, obs)))
                }
                _ => None,
            }
        }
        _ => None,
    };
    let bottle = between(text, "pour ", " over ")
        .map(|b| named(b, obs))
        .ok_or_else(|| format!("no \"pour ... over\" in {instruction:?}"))?;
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
        let phrase = target_phrase(over_clause);
        if phrase.is_empty() {
            return Err(format!("no pour target in {over_clause:?}"));
        }
        named(&phrase, obs)
    };
    let finally = between(text, "then put ", "")
        .and_then(|rest| after(rest, " in "))
        .map(|f| named(f, obs))
        .ok_or_else(|| format!("no final \"then put ... in ...\" in {instruction:?}"))?;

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
    if let Some((object, container)) = &first {
        memory.bind_text("first", object);
        memory.bind_text("first into", container);
    }
    memory.set_counter("done", 0);
    Ok(memory)
}

/// The press stages for `count` presses, then back to rest.
fn press_stages(count: u32) -> Vec<Stage> {
    let mut plan: Vec<Stage> = (1..=count)
        .map(|n| {
            // Why 1 of 1, not 3 of 5: a press is a transient event that one verification window
            // shows whole (`pressed` scans every proprioceptive sample of the window), and the
            // finger is down for a few arena steps only, never for three windows, so a 3-of-5
            // vote over windows could not fire on a real press. The evidence is the arm's own
            // encoders against the averaged button position (no VLM question, whose late
            // answers cannot time a press), and the re-arming latch stops one press counting
            // twice.
            skill_stage(&Skill::Press { n })
                .without_question()
                .vote(1, 1)
                .build()
        })
        .collect();
    plan.push(skill_stage(&Skill::Rest).build());
    plan
}

fn press_plan(instruction: &str, obs: &Observation) -> Result<Memory, String> {
    if !instruction.to_ascii_lowercase().contains("press ") {
        return Err(format!(
            "not a counting instruction: {instruction:?} (expected \"pour ...\" or \"press ...\")"
        ));
    }
    let count = parse_count(instruction)
        .or_else(|| obs.cue.as_deref().and_then(parse_count))
        .map(check_count)
        .transpose()?;
    let button = mentions(instruction, obs.names())
        .into_iter()
        .find(|name| name.contains("button"))
        .unwrap_or_else(|| "button".to_string());
    let plan = match count {
        Some(count) => press_stages(count),
        // No count yet: wait for the card (update builds the plan once it reads one).
        // No sub-instruction: no demonstration is labelled "read the card" (the policy gets the
        // task instruction).
        None => vec![stage(READ_CARD, "").build()],
    };
    let mut memory = Memory::new(plan);
    if let Some(cue) = &obs.cue {
        memory.bind_text("cue", cue.trim());
    }
    if let Some(count) = count {
        memory.bind_number("presses", f64::from(count));
    }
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

/// Where the fixture bound as text `role` ("over", "button", ...) is, as far as this memory
/// knows (its averaged position, else perception's report).
fn fixture_of(memory: &Memory, obs: &Observation, role: &str) -> Option<Vec3> {
    memory.fixture(obs, memory.text(role)?)
}

/// The same, from the bindings alone (`verify` has no observation).
fn fixture_bound(memory: &Memory, evidence: &Evidence, role: &str) -> Option<Vec3> {
    let name = memory.text(role)?;
    memory
        .point(&format!("{FIXTURE_PREFIX}{name}"))
        .or_else(|| evidence.keypoint(name).map(|k| k.position))
}

/// The VLM's "done" counts only at this confidence or more, the program's choice: the simulated
/// VLM (like a real one) answers about what it cannot see with a low-confidence guess.
const MIN_VLM_CONFIDENCE: f32 = 0.5;

/// d_r = the program's rule OR a confident VLM verdict.
fn judged(rule: bool, evidence: &Evidence, what: &str) -> Judgment {
    judge_confident(rule, evidence, what, MIN_VLM_CONFIDENCE)
}

impl Program for Counting {
    fn init(instruction: String, obs: Observation) -> Result<Memory, String> {
        let mut memory = if instruction.to_ascii_lowercase().contains("pour ") {
            pour_plan(&instruction, &obs)?
        } else {
            press_plan(&instruction, &obs)?
        };
        memory.bind_point("rest", obs.proprio.ee_position);
        Counting::observe(&mut memory, &obs);
        Counting::declare(&mut memory);
        Ok(memory)
    }

    fn select(memory: &Memory, obs: Observation, _instruction: &str) -> Result<Constraint, String> {
        let ee = &obs.proprio.ee_position;
        let term = match memory.skill() {
            // In the gripper: the policy lifts on its own.
            Some(Skill::Pick { object }) if obs.gripping(&object, GRASP_RADIUS_M) => None,
            // Down to the grasp once over it, and never at the other object.
            Some(Skill::Pick { object }) => {
                let Some(p) = memory.resting_or_located(&obs, &object) else {
                    return Ok(Constraint::none());
                };
                let grasp = approach_guarded(
                    ee,
                    p,
                    ABOVE_M,
                    GRASP_AT_M,
                    PICK_OVER_M,
                    GRASP_WEIGHT,
                    LOW_WEIGHT,
                );
                let c = ["first", "bottle"]
                    .iter()
                    .filter_map(|role| memory.text(role))
                    .filter(|other| *other != object)
                    .filter_map(|other| memory.seen(other))
                    .fold(Constraint::from(grasp), |c, spot| {
                        c.and(avoid(spot, AVOID_M).weight(AVOID_WEIGHT))
                    });
                return Ok(c);
            }
            Some(Skill::PlaceIn { container, .. }) => memory
                .fixture(&obs, &container)
                .map(|p| reach_above(p, ABOVE_M)),
            // Still tipped from the pour before, the bottle is held low over the target while
            // the policy turns it back. Upright, it is steered up to where the policy tips it
            // (the demonstrated pour tips high and turns back low): from the low pose after a
            // pour the policy alone may as well leave for the drainer, which is the count's
            // decision, the program's. There the tilt is the policy's.
            Some(Skill::Pour { .. }) if !memory.armed("pour") => {
                fixture_of(memory, &obs, "over").map(|p| reach_above(p, POUR_ABOVE_M))
            }
            Some(Skill::Pour { .. }) => fixture_of(memory, &obs, "over").and_then(|p| {
                let high = POUR_ABOVE_M + POUR_RISE_M;
                let up = ee.z >= p.z + high - POUR_HIGH_SLACK_M;
                steer_until_over(ee, p, high, POUR_OVER_M)
                    .or_else(|| (!up).then(|| reach_above(p, high)))
            }),
            // Lifted clear after a press until the press re-arms, then over the button, then
            // through it: past any button's actuation point, so that a press the program counts
            // is one the button registered.
            Some(Skill::Press { .. }) if !memory.armed("press") => {
                fixture_of(memory, &obs, "button").map(|p| reach_above(p, PRESS_LIFT_M))
            }
            Some(Skill::Press { .. }) => fixture_of(memory, &obs, "button").map(|p| {
                steer_until_over(ee, p, ABOVE_M, PRESS_OVER_M)
                    .unwrap_or_else(|| reach_above(p, -PRESS_PUSH_M))
            }),
            Some(Skill::Rest) => {
                // Back to rest, and never down onto the button again on the way (a press after
                // the last one is a task failed).
                let Some(rest) = memory.point("rest") else {
                    return Ok(Constraint::none());
                };
                let mut c = Constraint::from(reach(rest));
                if let Some(top) = fixture_of(memory, &obs, "button") {
                    c = c.and(keep_above(top.z + CLEAR_OF_BUTTON_M));
                }
                return Ok(c);
            }
            _ => None,
        };
        Ok(term.map_or_else(Constraint::none, Constraint::from))
    }

    fn verify(memory: &Memory, evidence: Evidence) -> Result<Judgment, String> {
        Ok(match memory.skill() {
            Some(Skill::Pick { object }) => {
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
                let opening = memory
                    .point(&format!("{FIXTURE_PREFIX}{container}"))
                    .or_else(|| evidence.keypoint(&container).map(|k| k.position));
                let rule =
                    opening.is_some_and(|c| released_in(&evidence, &object, &c, CONTAINER_HALF_M));
                judged(
                    rule,
                    &evidence,
                    &format!("the {object} let go over the {container}"),
                )
            }
            Some(Skill::Pour { n }) => judged(
                memory.latch("poured"),
                &evidence,
                &format!("pour {n} done (bottle held tipped over the target)"),
            ),
            Some(Skill::Press { n }) => {
                let rule = memory.armed("press")
                    && fixture_bound(memory, &evidence, "button")
                        .is_some_and(|top| pressed(&evidence, &top, PRESS_PAST_M, PRESS_RADIUS_M));
                judged(rule, &evidence, &format!("button pressed (press {n})"))
            }
            Some(Skill::Rest) => {
                let rule = memory.point("rest").is_some_and(|rest| {
                    !evidence.proprio.is_empty()
                        && evidence
                            .proprio
                            .iter()
                            .all(|p| p.ee_position.distance(&rest) <= REST_RADIUS_M)
                });
                judged(rule, &evidence, "the arm back at rest")
            }
            Some(_) => judged(false, &evidence, "a stage this program does not know"),
            None => judged(true, &evidence, "plan complete"),
        })
    }

    fn update(memory: &mut Memory, event: bool, obs: Observation) -> Result<(), String> {
        Counting::observe(memory, &obs);
        // The card read late: now the plan can be built.
        if memory.stage_name() == Some(READ_CARD)
            && let Some(cue) = obs.cue.as_deref()
            && let Some(count) = parse_count(cue)
        {
            let count = check_count(count)?;
            *memory.plan_mut() = press_stages(count);
            memory.set_active(0);
            memory.bind_text("cue", cue.trim());
            memory.bind_number("presses", f64::from(count));
            Counting::declare(memory);
            return Ok(());
        }
        // Re-arm the latches from what the arm does now.
        let roll = memory.number("grasp roll").unwrap_or(0.0);
        let tilt = (obs.proprio.wrist_roll() - roll).abs();
        memory.rearm_when("pour", tilt < UPRIGHT_RAD);
        if let Some(top) = fixture_of(memory, &obs, "button") {
            memory.rearm_when("press", obs.proprio.ee_position.z > top.z + PRESS_REARM_M);
        }
        let skill = memory.skill();
        // Pour 2 and later begin with the bottle still tipped from the pour before, and the
        // policy (demonstrated one pour, then turning the bottle back upright under "place the
        // bottle in its container") holds it tipped while told to pour: no pour can be counted
        // until it is upright again. So, until it is, the stage tells the policy the
        // demonstrated next step (the steering keeps the bottle over the target meanwhile).
        // The demonstrations press once or twice, then return to rest: after two presses the
        // policy, told "press 3", goes to rest. A third press and later are the same motor skill
        // as the first, so the stage gives the policy the first press's words (the count is the
        // program's).
        if let Some(Skill::Press { n }) = &skill
            && *n > DEMONSTRATED_PRESSES
        {
            let wanted = Skill::Press { n: 1 }.instruction();
            let active = memory.active() as usize;
            if let Some(stage) = memory.plan_mut().get_mut(active)
                && stage.instruction != wanted
            {
                stage.instruction = wanted;
            }
        }
        if let Some(Skill::Pour { n }) = &skill {
            let wanted = match (
                memory.armed("pour"),
                memory.text("bottle"),
                memory.text("finally"),
            ) {
                (false, Some(bottle), Some(finally)) => Skill::PlaceIn {
                    object: bottle.to_string(),
                    container: finally.to_string(),
                }
                .instruction(),
                _ => Skill::Pour { n: *n }.instruction(),
            };
            let active = memory.active() as usize;
            if let Some(stage) = memory.plan_mut().get_mut(active)
                && stage.instruction != wanted
            {
                stage.instruction = wanted;
            }
        }
        // A pour: the bottle tipped over the target at the ends of control steps for long enough.
        if let Some(Skill::Pour { n }) = &skill {
            let ee = &obs.proprio.ee_position;
            let over_target = fixture_of(memory, &obs, "over")
                .is_some_and(|o| ee.distance_xy(&o) <= POUR_RADIUS_M && ee.z > o.z);
            if tilt > TIPPED_RAD && over_target && memory.armed("pour") {
                let since = memory.number("tipped since").filter(|t| *t >= 0.0);
                match since {
                    Some(since) if obs.time_s - since >= POUR_HELD_S => {
                        memory.set_latch("poured", true);
                        memory.disarm("pour");
                        memory.bind_number("tipped since", -1.0);
                        info(&format!("pour {n} seen"));
                    }
                    Some(_) => {}
                    None => memory.bind_number("tipped since", obs.time_s),
                }
            } else if memory.number("tipped since").is_some_and(|t| t >= 0.0) {
                memory.bind_number("tipped since", -1.0);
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
            && let Some(c) = memory.fixture(&obs, container)
            && let_go_elsewhere(&obs, object, &c, DROPPED_M, GRASP_RADIUS_M)
            && memory.repick(object)
        {
            warn(&format!(
                "the {object} was let go outside the {container}: pick it again"
            ));
        }
        Counting::declare(memory);
        Ok(())
    }
}

impl Counting {
    /// Declare each stage's rule (`verify.rule`) from what the memory knows, so the host's
    /// one-source judgments (PACE's ablation arms) judge the same checks as `verify` where the
    /// check vocabulary can say them. A stage gets its rule once what it names is seen.
    /// - pick: [`holding_rule`], once the object is seen; place: [`released_at_rule`] over the
    ///   container, once it is seen; return to rest: the end effector within [`REST_RADIUS_M`] of
    ///   where it started (proprio; `verify` asks it of every sample of the window, the rule of
    ///   the latest);
    /// - pour and press: none. A pour is the bottle held tipped (the wrist's roll, which no check
    ///   reads) and each is counted once by a latch; a press is counted once by its re-arming
    ///   latch: a rule on the arm's pose alone would count one pour or press over and over.
    fn declare(memory: &mut Memory) {
        memory.declare_rules(|memory, skill| match skill {
            Skill::Pick { object } => memory.seen(object).map(|_| {
                holding_rule(
                    object,
                    memory.jaw_shut_at().as_ref(),
                    LIFTED_M,
                    GRASP_RADIUS_M,
                )
            }),
            Skill::PlaceIn { container, .. } => memory
                .point(&format!("{FIXTURE_PREFIX}{container}"))
                .map(|_| released_at_rule(Some(container), ABOVE_M, CONTAINER_HALF_M)),
            Skill::Rest => memory
                .point("rest")
                .map(|rest| vec![ee_near(rest, REST_RADIUS_M)]),
            _ => None,
        });
    }

    /// Fold this observation into what the memory knows: the fixtures' averaged positions and
    /// where the objects to pick rest.
    fn observe(memory: &mut Memory, obs: &Observation) {
        memory.track_grasp(obs);
        let fixtures: Vec<String> = ["over", "finally", "first into"]
            .iter()
            .filter_map(|role| memory.text(role).map(str::to_string))
            .collect();
        for f in &fixtures {
            memory.track_fixture(obs, f);
        }
        if let Some(button) = memory.text("button").map(str::to_string) {
            memory.track_fixture_up_to(obs, &button, BUTTON_SIGHTINGS);
        }
        let objects: Vec<String> = ["first", "bottle"]
            .iter()
            .filter_map(|role| memory.text(role).map(str::to_string))
            .collect();
        for o in &objects {
            memory.track_resting(obs, o, GRASP_RADIUS_M, MOVED_M);
        }
    }
}

export_program!(Counting);
