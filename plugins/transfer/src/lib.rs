//! # Transfer: move objects from one container into another
//!
//! The memory program for the arena's transferring tasks ("move the chocolate pudding and the
//! butter from cabinet 1 to cabinet 2") and sequence tasks ("put the butter, then the popcorn in the
//! basket, in that order"). Both list their objects in the order the stages run: pick the first,
//! place it in the destination, pick the next, ...
//!
//! Perception reports an object only once a camera has seen it, and a cabinet hides what lies in it
//! from the scene camera: the wrist camera sees inside only while the gripper is over the opening.
//! So the program:
//! - **finds** an object it has not seen by steering over the source's opening to look in; when the
//!   instruction names no source (the sequence tasks), it visits the containers in view other than
//!   the destination, one after the other, latching `looked in <container>` for each that showed
//!   nothing it still needs;
//! - **binds** each object when it is first seen (`seen <object>`, the average of its sightings
//!   while it lies still) and steers to that, never naming a keypoint perception has not reported;
//! - **remembers** which objects are done (`done <object>`), where each was picked from (`picked
//!   <object> at`), and the averaged position of every container (`at <container>`).
//!
//! Refined from the first draft (plugins/drafts/transfer):
//! - once the object is in the gripper the pick stage stops steering (its target rode 4 cm above
//!   the moving gripper until the lift was verified, pulling the arm up);
//! - an object let go outside the destination sends the plan back to its pick stage, with its
//!   new resting place remembered, instead of waiting forever for a placement that did not happen;
//! - the search for unseen objects and the averaged positions above (perception became honest);
//! - once over the object the pick stage steers down to the grasp pose instead of holding a target
//!   4 cm above it (which pulled the arm out of its own descent), brings an arm coming down beside
//!   the object back over it at full strength (the faded guidance let it close the jaw 3-4 cm
//!   beside it), and keeps the arm off every other object and off the spots the moved ones were
//!   picked from (the memoryless policy goes back to the first object's spot): `approach_guarded`
//!   and `avoid`, P(0) -> P on development seeds 10000.. and 20000.. in plugins/README.md; the
//!   place is guarded the same way, lightly (the policy let go some 5 cm short of the plate);
//! - a pick's VLM "holding" counts only while perception does not see the object
//!   (`judge_unless_seen`): where the detector sees it, the keypoint rule already judges held and
//!   lifted, and the simulated VLM's streaks of confident errors had advanced picks that never
//!   happened.
//!
//! Every threshold is the program's own knowledge of the SO-101 and of kitchen containers, each
//! with its reason; none is read from the simulator.

use hymes_sdk::*;

struct Transfer;

/// Steering target height above a keypoint, metres: the approach height the arena policy was
/// demonstrated (it descends and grasps on its own as the guidance fades near the target).
const ABOVE_M: f64 = 0.04;
/// Picking, the steering target comes down from [`ABOVE_M`] over the object to its centre (where
/// the demonstrations close the jaw) once the end effector is this close to it in the table
/// plane, metres: the SO-101's jaw closes on an object whose centre is within about 2 cm of the
/// tool point, plus some of perception's noise. A target left 4 cm above the object pulls the arm
/// back up out of the policy's own descent to the grasp.
const PICK_OVER_M: f64 = 0.03;
/// The grasp pose: this far above the object's keypoint (its centre), metres.
const GRASP_AT_M: f64 = 0.0;
/// The weight of the reach to the grasp pose (the approach's is 1).
const GRASP_WEIGHT: f64 = 1.0;
/// The weight of the approach while the end effector comes down beside the object (below
/// [`ABOVE_M`] over it, within [`BESIDE_M`] but not over it). Eq. 9 scales the guidance by the
/// progress made since the stage began, so a few centimetres off the object count as nearly done
/// and the guidance has faded to a few percent: too weak to stop a policy that descends 3-4 cm
/// beside the object (onto the spot it was demonstrated picking from); the heavier term brings it
/// back to full strength. Chosen on development seeds 10000.. and 20000.. (plugins/README.md:
/// grasp weights 1, 5, 20 without the guard first; then this; a heavy grasp term together with
/// the guard lost almost every episode).
const LOW_WEIGHT: f64 = 20.0;
/// The same guard for the place, lighter (the arm carries the object): the policy also lets go
/// some 5 cm short of the destination, where the faded guidance no longer holds it over it. As
/// the microwave program's (chosen there); here on development seeds 10000.. it changed
/// nothing, on 20000.. it lifted the transfers (plugins/README.md). The counting program's
/// places scored lower with it and keep the plain reach.
const PLACE_LOW_WEIGHT: f64 = 5.0;
/// Picking, the end effector is kept this far from the centre of every other object of the plan
/// (and from where each one already moved was picked), metres: about half an object's 5 cm width,
/// so a jaw closing there would take that object, while the target, at least an object's width
/// away, stays reachable.
const AVOID_M: f64 = 0.03;
/// The weight of those keep-out terms: heavy enough that entering one dominates the residual, so
/// eq. 9's scale comes back to full strength and pushes the arm out (a grasp at the wrong object
/// is the memory failure itself). Set by that reasoning, not swept.
const AVOID_WEIGHT: f64 = 100.0;
/// Searching: the end effector this far above a container's opening, metres. From a few
/// centimetres above a 9-10 cm opening the wrist camera, pointing down along the tool, sees its
/// whole floor.
const LOOK_M: f64 = 0.05;
/// Over an opening for the search: within this of its centre in the table plane, metres (well
/// inside any of the tasks' openings, so the camera's view is not cut by the rim)...
const LOOK_RADIUS_M: f64 = 0.02;
/// ... and no higher than this above it, metres (the search pose plus some slack).
const LOOK_MAX_ABOVE_M: f64 = 0.09;
/// Control steps over an opening before "nothing there" is concluded: the wrist camera's frame
/// reaches perception a step after the arm got there, so one more.
const LOOK_STEPS: i64 = 2;
/// A held object's centre is this close to the end effector, metres: the SO-101's jaw holds an
/// object's centre within about 2 cm of the tool point, plus perception's few-mm noise.
const GRASP_RADIUS_M: f64 = 0.035;
/// A held object has come up at least this far from where it lay, metres: several times
/// perception's ~5 mm noise, and well under a lift out of a container.
const LIFTED_M: f64 = 0.03;
/// A released object counts as in a container when its keypoint is this close to the opening's
/// centre along x and y, metres: the tasks' containers (cabinets, plates, a basket) are 9-10 cm
/// across, and an object released 4 cm off-centre still falls inside.
const CONTAINER_HALF_M: f64 = 0.04;
/// Let go further than this from the destination's centre, an object has missed it, metres
/// (past the widest of those containers' half widths plus perception noise).
const DROPPED_M: f64 = 0.065;
/// A resting object seen further than this from its averaged position has been moved, metres
/// (several times perception's noise).
const MOVED_M: f64 = 0.025;

/// Words that name a container an object can be put in (the program's vocabulary of the scene).
const CONTAINER_WORDS: [&str; 8] = [
    "cabinet", "drawer", "basket", "plate", "bowl", "tray", "box", "shelf",
];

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

/// The objects of the plan, in stage order.
fn objects(memory: &Memory) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for s in memory.plan() {
        if let Skill::Pick { object } = Skill::parse(&s.name)
            && !names.contains(&object)
        {
            names.push(object);
        }
    }
    names
}

/// Where the arm must not grasp while picking `object`: every other object of the plan where it
/// rests now, and where each one already moved was picked from (a memoryless policy goes back
/// there: it saw that spot's object picked first).
fn wrong_spots(memory: &Memory, object: &str) -> Vec<Vec3> {
    let mut spots = Vec::new();
    for other in objects(memory) {
        if other == object {
            continue;
        }
        if let Some(at) = memory.point(&format!("picked {other} at")) {
            spots.push(at);
        }
        if let Some(at) = memory.seen(&other) {
            spots.push(at);
        }
    }
    spots
}

/// Where to look for objects not seen yet: the named source, else every container in view other
/// than the destination, in the order perception first saw them.
fn candidates(memory: &Memory, obs: &Observation) -> Vec<String> {
    if let Some(source) = memory.text("source") {
        return vec![source.to_string()];
    }
    let destination = memory.text("destination").unwrap_or_default();
    obs.names()
        .filter(|n| *n != destination && CONTAINER_WORDS.iter().any(|w| n.contains(w)))
        .map(str::to_string)
        .collect()
}

/// The container to look into next for `object`: the first candidate not yet looked in (the last
/// one again once all were: the object may have been hidden behind another).
fn search_target(memory: &Memory, obs: &Observation) -> Option<String> {
    let all = candidates(memory, obs);
    all.iter()
        .find(|c| !memory.latch(&format!("looked in {c}")))
        .or(all.last())
        .cloned()
}

/// The VLM's "done" counts only at this confidence or more, the program's choice: the simulated
/// VLM (like a real one) answers about what it cannot see with a low-confidence guess.
const MIN_VLM_CONFIDENCE: f32 = 0.5;

/// d_r = the program's rule OR a confident VLM verdict.
fn judged(rule: bool, evidence: &Evidence, what: &str) -> Judgment {
    judge_confident(rule, evidence, what, MIN_VLM_CONFIDENCE)
}

impl Program for Transfer {
    fn init(instruction: String, obs: Observation) -> Result<Memory, String> {
        let parsed = parse(&instruction)?;
        if parsed.objects.is_empty() {
            return Err(format!("no objects in {instruction:?}"));
        }
        // No keypoint is required here: objects in a closed container are not seen yet, and the
        // containers are found by name when perception reports them.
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
            memory.set_latch(&format!("done {object}"), false);
        }
        Transfer::observe(&mut memory, &obs);
        Transfer::declare(&mut memory);
        Ok(memory)
    }

    fn select(memory: &Memory, obs: Observation, _instruction: &str) -> Result<Constraint, String> {
        let ee = &obs.proprio.ee_position;
        let target = match memory.skill() {
            // In the gripper: the policy lifts on its own.
            Some(Skill::Pick { object }) if obs.gripping(&object, GRASP_RADIUS_M) => None,
            Some(Skill::Pick { object }) => match memory.resting_or_located(&obs, &object) {
                // Down to the grasp once over it, back over it when coming down beside it, and
                // never at another object.
                Some(p) => {
                    let grasp = approach_guarded(
                        ee,
                        p,
                        ABOVE_M,
                        GRASP_AT_M,
                        PICK_OVER_M,
                        GRASP_WEIGHT,
                        LOW_WEIGHT,
                    );
                    let c = wrong_spots(memory, &object)
                        .into_iter()
                        .fold(Constraint::from(grasp), |c, spot| {
                            c.and(avoid(spot, AVOID_M).weight(AVOID_WEIGHT))
                        });
                    return Ok(c);
                }
                // Not seen yet: look into where it may be.
                None => search_target(memory, &obs)
                    .and_then(|c| memory.fixture(&obs, &c))
                    .map(|c| c.raised(LOOK_M)),
            },
            Some(Skill::PlaceIn { container, .. }) => {
                return Ok(memory
                    .fixture(&obs, &container)
                    .map(|p| {
                        approach_guarded(
                            ee,
                            p,
                            ABOVE_M,
                            ABOVE_M,
                            CONTAINER_HALF_M,
                            1.0,
                            PLACE_LOW_WEIGHT,
                        )
                    })
                    .map_or_else(Constraint::none, Constraint::from));
            }
            _ => None,
        };
        Ok(target.map_or_else(Constraint::none, |p| reach(p).into()))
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
            Some(_) => judged(false, &evidence, "a stage this program does not know"),
            None => judged(true, &evidence, "plan complete"),
        })
    }

    fn update(memory: &mut Memory, event: bool, obs: Observation) -> Result<(), String> {
        Transfer::observe(memory, &obs);
        let skill = memory.skill();
        if event {
            match &skill {
                Some(Skill::Pick { object }) => {
                    if let Some(at) = memory.seen(object) {
                        memory.bind_point(&format!("picked {object} at"), at);
                    }
                }
                Some(Skill::PlaceIn { object, .. }) => {
                    memory.set_latch(&format!("done {object}"), true);
                    info(&format!("{object} transferred"));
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
        } else if let Some(Skill::Pick { object }) = &skill
            && obs.keypoint(object).is_none()
        {
            Transfer::search(memory, &obs, object);
        }
        Transfer::declare(memory);
        Ok(())
    }
}

impl Transfer {
    /// Declare each stage's rule (`verify.rule`) from what the memory knows, so the host's
    /// one-source judgments (PACE's ablation arms) judge the same checks as `verify` where the
    /// check vocabulary can say them. A stage gets its rule once what it names is seen.
    /// - pick: [`holding_rule`] (jaw shut and the tool point lifted since it shut, proprio; the
    ///   tool point at the object's keypoint, perception), once the object is seen;
    /// - place: [`released_at_rule`] (let go, proprio; the release pose near the destination's
    ///   keypoint, perception), once it is seen.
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
            _ => None,
        });
    }

    /// Fold this observation into what the memory knows: the containers' averaged positions and
    /// where each object of the plan rests.
    fn observe(memory: &mut Memory, obs: &Observation) {
        memory.track_grasp(obs);
        let mut fixtures = candidates(memory, obs);
        if let Some(d) = memory.text("destination") {
            fixtures.push(d.to_string());
        }
        for f in &fixtures {
            memory.track_fixture(obs, f);
        }
        for object in objects(memory) {
            if memory.seen(&object).is_none() && obs.keypoint(&object).is_some() {
                info(&format!("found the {object}"));
            }
            memory.track_resting(obs, &object, GRASP_RADIUS_M, MOVED_M);
        }
    }

    /// Searching for `object`: count the control steps spent over the container being searched,
    /// and once it has shown nothing for [`LOOK_STEPS`], latch it as looked in.
    fn search(memory: &mut Memory, obs: &Observation, object: &str) {
        let Some(container) = search_target(memory, obs) else {
            return;
        };
        let Some(opening) = memory.fixture(obs, &container) else {
            return;
        };
        let counter = format!("looking in {container}");
        if over_opening(&obs.proprio, &opening, LOOK_RADIUS_M, LOOK_MAX_ABOVE_M) {
            if memory.increment(&counter) >= LOOK_STEPS
                && !memory.latch(&format!("looked in {container}"))
            {
                memory.set_latch(&format!("looked in {container}"), true);
                info(&format!("no {object} in the {container}"));
            }
        } else {
            memory.set_counter(&counter, 0);
        }
    }
}

export_program!(Transfer);
