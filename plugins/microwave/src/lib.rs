//! # Microwave: put one object inside, another where the first one was
//!
//! The memory program for the arena's occlusion tasks: "open the microwave, put the cookies inside,
//! put the chocolate pudding where the cookies was, then close the microwave".
//!
//! What must be remembered: where the first object stood. Once it is inside the microwave nothing
//! in the scene shows that spot, so the program remembers it before the object moves: while the
//! first object lies on the table its sightings are averaged (`seen <first>`), and when its pick is
//! verified that average is frozen as `origin`, where the second placement steers. The door is
//! judged by how far its handle has moved from where it was shut (`door shut at`, the average of
//! the handle's sightings before the arm reached it), or by its handle stopping at the end of its
//! rail while the hand pulled on (`door at its end`): how far a door runs varies per episode.
//!
//! Perception reports an item only once seen: both objects stand on the table and the microwave
//! and its door are fixtures, all in view from the start, but `init` names none of them as a
//! keypoint and refuses nothing for one not yet reported (each is bound when first seen).
//!
//! Refined from the first draft (plugins/drafts/microwave):
//! - once an object is in the gripper its pick stage stops steering;
//! - an object let go outside the microwave, or well away from the remembered spot, sends the plan
//!   back to its pick stage (with where it landed remembered);
//! - positions are averages over sightings (perception's positions are noisy), and the origin is
//!   the first object's resting place when it was picked, not its first noisy sighting;
//! - once over the object the pick stage steers down to the grasp pose instead of holding a
//!   target 4 cm above it, and an arm coming down beside it (the memoryless policy goes back to
//!   the first object's spot for the second) is steered back over it at full strength
//!   (`approach_guarded`), and so is an arm coming down beside the microwave's opening: P(0) -> P
//!   on development seeds 10000.. and 20000.. in plugins/README.md;
//! - a pick's VLM "holding" counts only while perception does not see the object
//!   (`judge_unless_seen`): where the detector sees it, the keypoint rule already judges held and
//!   lifted, and the simulated VLM's streaks of confident errors had advanced picks that never
//!   happened.
//!
//! Every threshold is the program's own knowledge of the SO-101 and of the task, each with its
//! reason; none is read from the simulator.

use hymes_sdk::*;

struct Microwave;

/// Steering target height above a keypoint, metres: the approach height the arena policy was
/// demonstrated (it descends and grasps on its own as the guidance fades near the target).
const ABOVE_M: f64 = 0.04;
/// A held object's centre is this close to the end effector, metres: the SO-101's jaw holds an
/// object's centre within about 2 cm of the tool point, plus perception's few-mm noise.
const GRASP_RADIUS_M: f64 = 0.035;
/// Picking, the steering target comes down from [`ABOVE_M`] over the object to its centre (where
/// the demonstrations close the jaw) once the end effector is this close to it in the table
/// plane, metres: the SO-101's jaw closes on an object whose centre is within about 2 cm of the
/// tool point, plus some of perception's noise.
const PICK_OVER_M: f64 = 0.03;
/// The grasp pose: this far above the object's keypoint (its centre), metres.
const GRASP_AT_M: f64 = 0.0;
/// The weight of the reach to the grasp pose (the approach's is 1). Unlike the transfer program's
/// 20, heavier grasp terms (5, 20) lost most occlusion episodes on development seeds 10000..
/// (plugins/README.md): these objects lie low (a box of cookies is 1-2 cm tall), and the heavy
/// pull toward its centre drove the arm into the table.
const GRASP_WEIGHT: f64 = 1.0;
/// The weight of the approach while the end effector comes down beside the object (below
/// [`ABOVE_M`] over it, within [`BESIDE_M`] but not over it): the memoryless policy comes down on
/// the spot the first object was picked from, 4-6 cm from the second, where eq. 9's guidance has
/// faded to a few percent; the heavier term brings it back to full strength. Chosen on development
/// seeds 10000.. (5 and 20 tried).
const LOW_WEIGHT: f64 = 20.0;
/// The same weight for the place into the microwave: lighter, since the arm carries the object
/// there and a full-strength pull made it lurch and drop it beside the microwave (a trace on
/// development seeds); chosen on development seeds 10000.. and 20000.. (20, 10 and 5 tried).
const PLACE_LOW_WEIGHT: f64 = 5.0;
/// A held object has come up at least this far from where it lay, metres: several times
/// perception's ~5 mm noise, well under a lift.
const LIFTED_M: f64 = 0.03;
/// A released object is inside the microwave when its keypoint is this close to the centre of its
/// opening along x and y, metres (a countertop microwave's cavity is some 9-10 cm across here).
const CONTAINER_HALF_M: f64 = 0.04;
/// The second object is where the first one was when its centre is this close to the origin in
/// the table plane, metres: half the width of the objects (about 5 cm), so it covers the spot.
const ORIGIN_RADIUS_M: f64 = 0.025;
/// A resting object's keypoint is at most this far above the origin's, metres: the objects' centres
/// differ in height by up to 1 cm, plus perception's noise; a held one is well above that.
const RESTING_RISE_M: f64 = 0.025;
/// The door is open once its handle has moved this far from shut in the table plane, metres, or
/// once it has reached the end of its rail ([`LEFT_BEHIND_M`]). How far a door's rail runs
/// differs from microwave to microwave (the bench varies it per episode, EVALUATION.md rule 1:
/// 5.6-10.4 cm); a door pulled to the end of its rail is open whatever its travel, and one
/// pulled 7.5 cm is open wide enough on any of them (past 70 % of the longest; an object needs
/// it half open).
const OPENED_M: f64 = 0.075;
/// The handle has reached the end of its rail when the jaw is shut on it, it has moved at least
/// [`DOOR_MOVED_M`] from shut, and it is this far, metres, from where it would be had it kept
/// following the hand (the tool point now plus the handle's offset from it when the jaw shut):
/// a held handle rides with the hand, so one left this far behind has stopped (three times
/// perception's noise).
const LEFT_BEHIND_M: f64 = 0.015;
/// ... (a door that has not moved this far, metres, has not been pulled yet).
const DOOR_MOVED_M: f64 = 0.03;
/// The door is shut with its handle within this distance of where it was shut in the table plane,
/// metres: under a tenth of the shortest rail the bench varies (5.6 cm), about perception's noise
/// on one sighting (a door still ajar is centimetres off).
const SHUT_M: f64 = 0.005;
/// The handle is averaged as "shut" until the tool first comes this close to it, metres (about
/// to pull it).
const HANDLE_CLEAR_M: f64 = 0.05;
/// Let go further than this from the microwave's centre, an object has missed it, metres.
const MISSED_CONTAINER_M: f64 = 0.065;
/// Let go further than this from the origin, the second object must be placed again, metres.
const MISSED_ORIGIN_M: f64 = 0.035;
/// A resting object seen further than this from its averaged position has been moved, metres.
const MOVED_M: f64 = 0.025;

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

/// How far the door handle has moved from shut in the table plane, as perception reports it now.
fn door_travel(memory: &Memory, keypoints: &[Keypoint]) -> Option<f64> {
    let door = memory.text("door")?;
    let shut = memory.point("door shut at")?;
    keypoint(keypoints, door).map(|k| k.position.distance_xy(&shut))
}

/// Where a held handle would be had it kept following the hand: the tool point `ee` plus the
/// handle's offset from the tool point when the jaw shut on it (`shut` the handle then, `grasp`
/// the tool point then).
fn following(ee: &Vec3, shut: &Vec3, grasp: &Vec3) -> Vec3 {
    vec3(
        ee.x + shut.x - grasp.x,
        ee.y + shut.y - grasp.y,
        ee.z + shut.z - grasp.z,
    )
}

/// The VLM's "done" counts only at this confidence or more, the program's choice: the simulated
/// VLM (like a real one) answers about what it cannot see with a low-confidence guess.
const MIN_VLM_CONFIDENCE: f32 = 0.5;

/// d_r = the program's rule OR a confident VLM verdict.
fn judged(rule: bool, evidence: &Evidence, what: &str) -> Judgment {
    judge_confident(rule, evidence, what, MIN_VLM_CONFIDENCE)
}

impl Program for Microwave {
    fn init(instruction: String, obs: Observation) -> Result<Memory, String> {
        let p = parse(&instruction)?;
        let door = door_of(&p.container);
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
        memory.bind_text("container", &p.container);
        memory.bind_text("first", &p.first);
        memory.bind_text("second", &p.second);
        memory.bind_text("door", &door);
        Microwave::observe(&mut memory, &obs);
        Microwave::declare(&mut memory);
        Ok(memory)
    }

    fn select(memory: &Memory, obs: Observation, _instruction: &str) -> Result<Constraint, String> {
        let ee = &obs.proprio.ee_position;
        let target = match memory.skill() {
            // In the gripper: the policy lifts on its own.
            Some(Skill::Pick { object }) if obs.gripping(&object, GRASP_RADIUS_M) => None,
            // Down to the grasp once over it, and back over it when coming down beside it (the
            // memoryless policy goes back to the spot the first object was picked from).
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
                return Ok(grasp.into());
            }
            // Over the opening; brought back over it when coming down beside it (the cookies let
            // go over the rim fall outside). Not for the remembered spot: guarding that one
            // scored lower on development seeds (plugins/README.md).
            Some(Skill::PlaceIn { container, .. }) => memory.fixture(&obs, &container).map(|p| {
                approach_guarded(
                    ee,
                    p,
                    ABOVE_M,
                    ABOVE_M,
                    CONTAINER_HALF_M,
                    1.0,
                    PLACE_LOW_WEIGHT,
                )
            }),
            Some(Skill::PlaceWhere { .. }) => {
                memory.point("origin").map(|p| reach_above(p, ABOVE_M))
            }
            // Opening and closing are not aliased: the policy does them on its own.
            _ => None,
        };
        Ok(target.map_or_else(Constraint::none, Constraint::from))
    }

    fn verify(memory: &Memory, evidence: Evidence) -> Result<Judgment, String> {
        let released = evidence
            .latest()
            .is_some_and(|p| p.gripper >= GRIPPER_RELEASED);
        Ok(match memory.skill() {
            Some(Skill::Open { thing }) => {
                let rule = released
                    && (memory.latch("door at its end")
                        || door_travel(memory, &evidence.keypoints).is_some_and(|d| d >= OPENED_M));
                judged(
                    rule,
                    &evidence,
                    &format!("the {thing} door open and let go"),
                )
            }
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
                    &format!("the {object} let go in the {container}"),
                )
            }
            Some(Skill::PlaceWhere { object, other }) => {
                let rule = memory.point("origin").is_some_and(|origin| {
                    resting_near(&evidence, &object, &origin, ORIGIN_RADIUS_M, RESTING_RISE_M)
                });
                judged(
                    rule,
                    &evidence,
                    &format!("the {object} resting where the {other} was"),
                )
            }
            Some(Skill::Close { thing }) => {
                let rule = door_travel(memory, &evidence.keypoints).is_some_and(|d| d <= SHUT_M);
                judged(rule, &evidence, &format!("the {thing} door shut"))
            }
            Some(_) => judged(false, &evidence, "a stage this program does not know"),
            None => judged(true, &evidence, "plan complete"),
        })
    }

    fn update(memory: &mut Memory, event: bool, obs: Observation) -> Result<(), String> {
        Microwave::observe(memory, &obs);
        if event {
            // The first object's pick is verified: where it rested is the origin, remembered
            // before anything else can move it.
            if let Some(Skill::Pick { object }) = memory.skill()
                && memory.text("first") == Some(object.as_str())
                && let Some(at) = memory.seen(&object)
            {
                memory.bind_point("origin", at);
                info(&format!("the {object} stood at {:.3},{:.3}", at.x, at.y));
            }
            memory.advance();
        } else if let Some((object, place, missed)) = Microwave::placement(memory, &obs)
            && let_go_elsewhere(&obs, &object, &place, missed, GRASP_RADIUS_M)
            && memory.repick(&object)
        {
            warn(&format!(
                "the {object} was let go in the wrong place: pick it again"
            ));
        }
        Microwave::declare(memory);
        Ok(())
    }
}

impl Microwave {
    /// Declare each stage's rule (`verify.rule`) from what the memory knows, so the host's
    /// one-source judgments (PACE's ablation arms) judge the same checks as `verify` where the
    /// check vocabulary can say them. A stage gets its rule once what it names is seen.
    /// - pick: [`holding_rule`], once the object is seen; place in the microwave:
    ///   [`released_at_rule`] at its keypoint, once it is seen; place where the first one was:
    ///   [`released_at_rule`] without a keypoint (the let-go alone, proprio: the remembered
    ///   `origin` is perception's, and no check can name it);
    /// - open and close: none. The door is judged by how far its handle's keypoint has moved
    ///   from where it was shut, a keypoint-to-point distance no check can say; and a let-go
    ///   gripper alone (open's other half) already holds before the door is touched.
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
            Skill::PlaceWhere { .. } => memory
                .point("origin")
                .map(|_| released_at_rule(None, ABOVE_M, ORIGIN_RADIUS_M)),
            _ => None,
        });
    }

    /// Fold this observation into what the memory knows: the microwave's averaged position, where
    /// the door handle stood shut (while the arm is not at it and the door not yet opened), where
    /// the objects rest, and, until the first object is picked, the origin.
    fn observe(memory: &mut Memory, obs: &Observation) {
        memory.track_grasp(obs);
        if let Some(container) = memory.text("container").map(str::to_string) {
            memory.track_fixture(obs, &container);
        }
        // The handle stands shut until the arm first reaches it: average it until then.
        if let Some(door) = memory.text("door").map(str::to_string)
            && !memory.latch("door reached")
            && let Some(k) = obs.keypoint(&door)
        {
            if memory.active() > 0
                || k.position.distance(&obs.proprio.ee_position) <= HANDLE_CLEAR_M
            {
                memory.set_latch("door reached", true);
            } else if let Some(shut) = memory.track_fixture(obs, &door) {
                memory.bind_point("door shut at", shut);
            }
        }
        // The door pulled to the end of its rail: the handle stopped while the hand went on.
        if memory.active() == 0
            && obs.proprio.gripper <= GRIPPER_SHUT
            && let Some(door) = memory.text("door")
            && let Some(k) = obs.keypoint(door).filter(|k| k.visible)
            && let (Some(shut), Some(grasp)) = (memory.point("door shut at"), memory.jaw_shut_at())
            && door_travel(memory, &obs.keypoints).is_some_and(|d| d >= DOOR_MOVED_M)
            && k.position
                .distance(&following(&obs.proprio.ee_position, &shut, &grasp))
                >= LEFT_BEHIND_M
            && !memory.latch("door at its end")
        {
            memory.set_latch("door at its end", true);
            info("the door handle reached the end of its rail");
        }
        for role in ["first", "second"] {
            if let Some(object) = memory.text(role).map(str::to_string) {
                memory.track_resting(obs, &object, GRASP_RADIUS_M, MOVED_M);
            }
        }
        // Until the first object is picked, the origin is where it rests now.
        let first_picked = memory.active() > 1;
        if !first_picked
            && let Some(first) = memory.text("first").map(str::to_string)
            && let Some(at) = memory.seen(&first)
        {
            memory.bind_point("origin", at);
        }
    }

    /// Where the active place stage should have put its object, and how far off counts as missed.
    fn placement(memory: &Memory, obs: &Observation) -> Option<(String, Vec3, f64)> {
        match memory.skill()? {
            Skill::PlaceIn { object, container } => {
                Some((object, memory.fixture(obs, &container)?, MISSED_CONTAINER_M))
            }
            Skill::PlaceWhere { object, .. } => {
                Some((object, memory.point("origin")?, MISSED_ORIGIN_M))
            }
            _ => None,
        }
    }
}

export_program!(Microwave);
