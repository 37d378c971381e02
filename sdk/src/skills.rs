//! The stage vocabulary of tabletop memory tasks, and the evidence rules that judge each stage.
//!
//! RoboMemArena (and hymes' arena) name their ordered primitive stages in a small grammar: "pick
//! butter", "place butter in plate 2", "pour 1", "press 2", "open microwave", "place popcorn where
//! cream cheese was", "close microwave", "pick red block again", "put red block back on pad 2",
//! "lift green block". A program that names its stages the same way gets names the arena, its
//! simulated VLM and its reports recognise. [`Skill`] is that grammar both ways: [`Skill::name`]
//! writes a name, [`Skill::parse`] reads one back (so `select` and `verify` can dispatch on the
//! active stage without extra bookkeeping), and [`skill_stage`] starts a stage for it with the
//! sub-instruction and VLM question filled in.
//!
//! The rules ([`holding`], [`released_in`], [`resting_near`], [`pressed`], [`tipped`],
//! [`travel`]) are proprioceptive and keypoint tests on the verification window (the `verify`
//! evidence); they take every threshold as an argument, so each program owns its numbers.
//! [`reach_above`] is the steering term the arena policy follows best: a reach target some
//! centimetres above a keypoint, over every chunk step.

use crate::{
    Evidence, Memory, Observation, ProprioCheck, StageBuilder, Term, Vec3, ee_above, ee_near,
    gripper_above, gripper_below, reach, stage,
};

/// Gripper opening (0 closed .. 1 open) at or below which the jaw counts as shut. The robot's own
/// knowledge of its gripper: the SO-101's jaw spans about 10 cm wide open, so an opening of 0.3
/// (about 3 cm) is closed onto anything the tabletop tasks handle.
pub const GRIPPER_SHUT: f64 = 0.3;
/// Gripper opening at or above which a held object counts as let go: more than half open (about
/// 5 cm), wider than any object the tasks handle, so nothing stays pinched in the jaw.
pub const GRIPPER_RELEASED: f64 = 0.55;

/// The name of [`Skill::Rest`]'s stage.
pub const REST_STAGE: &str = "return to rest";

/// What a stage does, read from (and written as) its name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Skill {
    /// "pick X": grasp the object and lift it.
    Pick { object: String },
    /// "pick X again": grasp an object a second time (put-back tasks).
    PickAgain { object: String },
    /// "place X in C": release the held object into a container.
    PlaceIn { object: String, container: String },
    /// "place X where Y was": release the held object on the table where another object stood.
    PlaceWhere { object: String, other: String },
    /// "put X back on P": release the held object on the place it came from.
    PutBack { object: String, place: String },
    /// "lift X": hold the object up.
    Lift { object: String },
    /// "pour N": the N-th pour.
    Pour { n: u32 },
    /// "press N": the N-th press.
    Press { n: u32 },
    /// "open X": open a door or drawer by its handle.
    Open { thing: String },
    /// "close X".
    Close { thing: String },
    /// "return to rest": bring the arm back to the pose it started the episode in (a finished task
    /// leaves the arm at rest, not on the button it last pressed).
    Rest,
    /// Any other name.
    Other(String),
}

impl Skill {
    /// Read a stage name: `Skill::parse("place butter in plate 2")` is
    /// `PlaceIn { object: "butter", container: "plate 2" }`. Names outside the grammar are
    /// [`Skill::Other`].
    pub fn parse(name: &str) -> Skill {
        let name = name.trim();
        let owned = |s: &str| s.trim().to_string();
        let numbered = |rest: &str| rest.trim().parse::<u32>().ok();
        if let Some(rest) = name.strip_prefix("pick ") {
            return match rest.strip_suffix(" again") {
                Some(object) => Skill::PickAgain {
                    object: owned(object),
                },
                None => Skill::Pick {
                    object: owned(rest),
                },
            };
        }
        if let Some(rest) = name.strip_prefix("place ") {
            if let Some((object, other)) = rest
                .strip_suffix(" was")
                .and_then(|r| r.split_once(" where "))
            {
                return Skill::PlaceWhere {
                    object: owned(object),
                    other: owned(other),
                };
            }
            if let Some((object, container)) = rest.split_once(" in ") {
                return Skill::PlaceIn {
                    object: owned(object),
                    container: owned(container),
                };
            }
        }
        if let Some((object, place)) = name
            .strip_prefix("put ")
            .and_then(|r| r.split_once(" back on "))
        {
            return Skill::PutBack {
                object: owned(object),
                place: owned(place),
            };
        }
        if let Some(object) = name.strip_prefix("lift ") {
            return Skill::Lift {
                object: owned(object),
            };
        }
        if let Some(n) = name.strip_prefix("pour ").and_then(numbered) {
            return Skill::Pour { n };
        }
        if let Some(n) = name.strip_prefix("press ").and_then(numbered) {
            return Skill::Press { n };
        }
        if let Some(thing) = name.strip_prefix("open ") {
            return Skill::Open {
                thing: owned(thing),
            };
        }
        if name == REST_STAGE {
            return Skill::Rest;
        }
        if let Some(thing) = name.strip_prefix("close ") {
            return Skill::Close {
                thing: owned(thing),
            };
        }
        Skill::Other(name.to_string())
    }

    /// The stage name for this skill (the inverse of [`Skill::parse`]).
    pub fn name(&self) -> String {
        match self {
            Skill::Pick { object } => format!("pick {object}"),
            Skill::PickAgain { object } => format!("pick {object} again"),
            Skill::PlaceIn { object, container } => format!("place {object} in {container}"),
            Skill::PlaceWhere { object, other } => format!("place {object} where {other} was"),
            Skill::PutBack { object, place } => format!("put {object} back on {place}"),
            Skill::Lift { object } => format!("lift {object}"),
            Skill::Pour { n } => format!("pour {n}"),
            Skill::Press { n } => format!("press {n}"),
            Skill::Open { thing } => format!("open {thing}"),
            Skill::Close { thing } => format!("close {thing}"),
            Skill::Rest => REST_STAGE.to_string(),
            Skill::Other(name) => name.clone(),
        }
    }

    /// The sub-instruction the policy gets while this skill's stage is active: the stage name for
    /// the motor skills the arena's demonstrations are labelled with (their stages carry these
    /// names), empty for [`Skill::Rest`] and [`Skill::Other`], which no demonstration is labelled
    /// with: the loop then gives the policy the task instruction.
    pub fn instruction(&self) -> String {
        match self {
            Skill::Rest | Skill::Other(_) => String::new(),
            skill => skill.name(),
        }
    }

    /// The object the skill handles, if it handles one.
    pub fn object(&self) -> Option<&str> {
        match self {
            Skill::Pick { object }
            | Skill::PickAgain { object }
            | Skill::PlaceIn { object, .. }
            | Skill::PlaceWhere { object, .. }
            | Skill::PutBack { object, .. }
            | Skill::Lift { object } => Some(object),
            _ => None,
        }
    }

    /// The question put to the VLM about this skill's completion (`None` for [`Skill::Other`]).
    pub fn question(&self) -> Option<String> {
        let times = |n: u32| {
            if n == 1 {
                "once".to_string()
            } else {
                format!("{n} times")
            }
        };
        Some(match self {
            Skill::Pick { object } | Skill::PickAgain { object } => {
                format!("Is the robot holding the {object}?")
            }
            Skill::PlaceIn { object, container } => format!("Is the {object} in the {container}?"),
            Skill::PlaceWhere { object, other } => {
                format!("Is the {object} on the table where the {other} was?")
            }
            Skill::PutBack { object, place } => format!("Is the {object} back on the {place}?"),
            Skill::Lift { object } => format!("Is the robot holding the {object} up in the air?"),
            Skill::Pour { n } => format!("Has the robot poured at least {} so far?", times(*n)),
            Skill::Press { n } => {
                format!("Has the button been pressed at least {} so far?", times(*n))
            }
            Skill::Open { thing } => format!("Is the {thing} open?"),
            Skill::Close { thing } => format!("Is the {thing} closed?"),
            Skill::Rest => "Is the arm back at rest?".to_string(),
            Skill::Other(_) => return None,
        })
    }
}

impl Memory {
    /// The active stage's skill, or `None` once the plan is complete.
    pub fn skill(&self) -> Option<Skill> {
        self.stage_name().map(Skill::parse)
    }

    /// Go back to the previous stage when it picks `object` ("pick X" or "pick X again"), so that
    /// an object let go in the wrong place is picked again; returns whether it went back. Any
    /// other previous stage (a pour before the bottle is put away) is not undone.
    pub fn repick(&mut self, object: &str) -> bool {
        let previous = (self.active as usize)
            .checked_sub(1)
            .and_then(|i| self.plan.get(i))
            .map(|s| Skill::parse(&s.name));
        let picks = matches!(
            previous,
            Some(Skill::Pick { object: o } | Skill::PickAgain { object: o }) if o == object
        );
        if picks {
            self.retreat();
        }
        picks
    }
}

impl Memory {
    /// Declare `rule` as the verification rule (`verify.rule`) of every stage named `stage`: the
    /// checks the host can judge from one evidence source at a time (PACE's ablation arms). The
    /// plan is written back only when a rule changes.
    pub fn declare(&mut self, stage: &str, rule: &[ProprioCheck]) {
        let stale = self
            .plan
            .iter()
            .any(|s| s.name == stage && s.verify.rule != rule);
        if stale {
            for s in self.plan_mut().iter_mut().filter(|s| s.name == stage) {
                s.verify.rule = rule.to_vec();
            }
        }
    }

    /// [`declare`](Memory::declare) the rule `rule_for` gives each stage of the plan, read as a
    /// [`Skill`]; a stage it gives none keeps the rule it has.
    pub fn declare_rules(
        &mut self,
        rule_for: impl Fn(&Memory, &Skill) -> Option<Vec<ProprioCheck>>,
    ) {
        let skills: Vec<Skill> = self.plan.iter().map(|s| Skill::parse(&s.name)).collect();
        for skill in skills {
            if let Some(rule) = rule_for(self, &skill) {
                self.declare(&skill.name(), &rule);
            }
        }
    }
}

/// The binding [`Memory::track_grasp`] keeps: where the tool point was when the jaw last shut.
pub const JAW_SHUT_AT: &str = "jaw shut at";
/// The latch [`Memory::track_grasp`] keeps: the jaw is shut (set at [`GRIPPER_SHUT`], cleared at
/// [`GRIPPER_RELEASED`]).
const JAW_SHUT: &str = "jaw shut";

impl Memory {
    /// Follow the robot's own jaw (proprioception only): when it shuts (at or below
    /// [`GRIPPER_SHUT`]) remember where the tool point was ([`JAW_SHUT_AT`]); when it opens again
    /// (at or above [`GRIPPER_RELEASED`]) forget that a grasp is on. Call it on every observation
    /// of a program that declares [`holding_rule`]s.
    pub fn track_grasp(&mut self, observation: &Observation) {
        let p = &observation.proprio;
        if p.gripper <= GRIPPER_SHUT && !self.latch(JAW_SHUT) {
            self.set_latch(JAW_SHUT, true);
            self.bind_point(JAW_SHUT_AT, p.ee_position);
        } else if p.gripper >= GRIPPER_RELEASED && self.latch(JAW_SHUT) {
            self.set_latch(JAW_SHUT, false);
        }
    }

    /// Where the tool point was when the jaw shut, while it stays shut ([`Memory::track_grasp`]).
    pub fn jaw_shut_at(&self) -> Option<Vec3> {
        self.latch(JAW_SHUT)
            .then(|| self.point(JAW_SHUT_AT))
            .flatten()
    }
}

/// The declarable part of [`holding`], for a stage's rule, by source (EVALUATION.md rule 1:
/// proprioception is the robot's own sensing; a check against a perceived position is
/// perception):
/// - proprio: the jaw shut (at or below [`GRIPPER_SHUT`]) and the end effector at least
///   `lifted_m` above where it was when the jaw shut (`jaw_shut_at`, [`Memory::jaw_shut_at`]: a
///   held object rides with the tool point, so the tool's lift since the grasp stands for the
///   object's). With no grasp on (`None`) the proprio part cannot hold: the jaw both shut and let
///   go;
/// - perception: the end effector within `radius_m` of `object`'s keypoint.
///
/// Declare it only once perception has reported `object`.
pub fn holding_rule(
    object: &str,
    jaw_shut_at: Option<&Vec3>,
    lifted_m: f64,
    radius_m: f64,
) -> Vec<ProprioCheck> {
    let lifted = match jaw_shut_at {
        Some(at) => ee_above(at.z + lifted_m),
        None => gripper_above(GRIPPER_RELEASED),
    };
    vec![
        gripper_below(GRIPPER_SHUT),
        lifted,
        ee_near(object, radius_m),
    ]
}

/// The declarable part of [`released_in`] and [`resting_near`], for a stage's rule, by source:
/// - proprio: the gripper let go (at or above [`GRIPPER_RELEASED`]);
/// - perception, with `keypoint` (the place's reported keypoint: a container, a pad): the end
///   effector within `above_m + half_extent_m` of its live position: the release pose is at most
///   `above_m` over it (the height a program steers to before letting go) and, for the object to
///   land within `half_extent_m` of it, about that far off it in the table plane.
///
/// A place that is no keypoint (where an object stood, remembered from sightings) has no
/// perception part: a fixed point the program took from perception would pass for the robot's
/// own sensing. The object's own keypoint is not checked: the rule's checks are on the end
/// effector.
pub fn released_at_rule(
    keypoint: Option<&str>,
    above_m: f64,
    half_extent_m: f64,
) -> Vec<ProprioCheck> {
    let mut rule = vec![gripper_above(GRIPPER_RELEASED)];
    if let Some(name) = keypoint {
        rule.push(ee_near(name, above_m + half_extent_m));
    }
    rule
}

/// A stage for `skill`: its name, the policy's sub-instruction ([`Skill::instruction`]) and the
/// VLM question. Add steering, checks and a vote as usual.
pub fn skill_stage(skill: &Skill) -> StageBuilder {
    let name = skill.name();
    let builder = stage(&name, &skill.instruction());
    match skill.question() {
        Some(q) => builder.ask(&q),
        None => builder,
    }
}

/// Steer toward a point `height_m` above `point`, over every chunk step: the reach the arena
/// policy follows best (its own grasp takes over as the guidance fades near the target).
pub fn reach_above(point: Vec3, height_m: f64) -> Term {
    reach(point.raised(height_m))
}

/// Steer toward `point`: to `above_m` over it while the end effector `ee` is further than
/// `over_m` from it in the table plane, then to `at_m` over it. Far away, the approach height
/// keeps the arm clear of what stands around; once over it, the target comes down to the pose the
/// skill ends in (the grasp, the release), so the guidance keeps the end effector on the right
/// object or spot (where memory matters: which one) without pulling it back up out of the
/// policy's own descent, which a reach toward the approach point would fight.
pub fn approach(ee: &Vec3, point: Vec3, above_m: f64, at_m: f64, over_m: f64) -> Term {
    approach_weighted(ee, point, above_m, at_m, over_m, 1.0)
}

/// [`approach`] with the term over the point weighted `at_weight` (the approach's weight is 1).
pub fn approach_weighted(
    ee: &Vec3,
    point: Vec3,
    above_m: f64,
    at_m: f64,
    over_m: f64,
    at_weight: f64,
) -> Term {
    if ee.distance_xy(&point) > over_m {
        reach_above(point, above_m)
    } else {
        reach_above(point, at_m).weight(at_weight)
    }
}

/// Within this distance of a steering point in the table plane, metres, an end effector below
/// the approach height is coming down beside it ([`approach_guarded`]): two widths of the
/// tabletop objects (about 5 cm), where the neighbouring object or spot a memoryless policy
/// confuses with the right one stands. Further out the arm is still travelling.
pub const BESIDE_M: f64 = 0.10;

/// [`approach_weighted`], and the approach weighted `low_weight` too while the end effector is
/// below the approach height beside the point (within [`BESIDE_M`] but not over it): coming down
/// there, the arm is on its way to the wrong place (a memoryless policy's demonstrated spot), and
/// eq. 9's guidance, faded by the progress already made, is too weak to bring it over.
pub fn approach_guarded(
    ee: &Vec3,
    point: Vec3,
    above_m: f64,
    at_m: f64,
    over_m: f64,
    at_weight: f64,
    low_weight: f64,
) -> Term {
    let term = approach_weighted(ee, point, above_m, at_m, over_m, at_weight);
    let off = ee.distance_xy(&point);
    if off > over_m && off <= BESIDE_M && ee.z < point.z + above_m {
        term.weight(low_weight)
    } else {
        term
    }
}

/// Steer toward a point `above_m` over `point` until the end effector `ee` is over it (within
/// `over_m` of it in the table plane), then not at all (`None`, [`crate::Constraint::none`]): for
/// a skill whose last part is the policy's own motion in place (a pour's tilt, a press), which any
/// reach would fight.
pub fn steer_until_over(ee: &Vec3, point: Vec3, above_m: f64, over_m: f64) -> Option<Term> {
    (ee.distance_xy(&point) > over_m).then(|| reach_above(point, above_m))
}

/// The window's latest sample shows the jaw shut on `object`: gripper at or below
/// [`GRIPPER_SHUT`], the object's keypoint visible within `radius_m` of the end effector and at
/// least `lifted_m` above `rest` (where it lay: a failed grasp leaves it there).
pub fn holding(
    evidence: &Evidence,
    object: &str,
    rest: &Vec3,
    lifted_m: f64,
    radius_m: f64,
) -> bool {
    let (Some(p), Some(k)) = (evidence.latest(), evidence.keypoint(object)) else {
        return false;
    };
    p.gripper <= GRIPPER_SHUT
        && k.visible
        && k.position.distance(&p.ee_position) <= radius_m
        && k.position.z >= rest.z + lifted_m
}

/// The gripper has let go (at or above [`GRIPPER_RELEASED`]) and `object`'s keypoint lies over
/// `container`'s footprint: within `half_extent_m` of its centre along x and along y. Works for
/// occluding containers too: a hidden object keeps the position it was last seen at, over the
/// opening it was dropped into.
pub fn released_in(
    evidence: &Evidence,
    object: &str,
    container: &Vec3,
    half_extent_m: f64,
) -> bool {
    let (Some(p), Some(k)) = (evidence.latest(), evidence.keypoint(object)) else {
        return false;
    };
    p.gripper >= GRIPPER_RELEASED
        && (k.position.x - container.x).abs() <= half_extent_m
        && (k.position.y - container.y).abs() <= half_extent_m
}

/// The gripper has let go and `object` is visible, within `radius_m` of `spot` in the table plane
/// and no more than `max_rise_m` above it (resting there, not hovering).
pub fn resting_near(
    evidence: &Evidence,
    object: &str,
    spot: &Vec3,
    radius_m: f64,
    max_rise_m: f64,
) -> bool {
    let (Some(p), Some(k)) = (evidence.latest(), evidence.keypoint(object)) else {
        return false;
    };
    p.gripper >= GRIPPER_RELEASED
        && k.visible
        && k.position.distance_xy(spot) <= radius_m
        && k.position.z <= spot.z + max_rise_m
}

/// Some sample of the window has the end effector more than `depth_m` below `top` (a button's
/// top) within `radius_m` of it in the table plane. Scans every sample: a press lasts a few steps.
pub fn pressed(evidence: &Evidence, top: &Vec3, depth_m: f64, radius_m: f64) -> bool {
    evidence
        .proprio
        .iter()
        .any(|p| p.ee_position.distance_xy(top) <= radius_m && p.ee_position.z < top.z - depth_m)
}

/// Every sample of the (non-empty) window has the wrist rolled more than `min_tilt_rad` away from
/// `roll_at_grasp` with the end effector above `over` and within `radius_m` of it in the table
/// plane: a held bottle tipped over a target.
pub fn tipped(
    evidence: &Evidence,
    roll_at_grasp: f64,
    min_tilt_rad: f64,
    over: &Vec3,
    radius_m: f64,
) -> bool {
    !evidence.proprio.is_empty()
        && evidence.proprio.iter().all(|p| {
            (p.wrist_roll() - roll_at_grasp).abs() > min_tilt_rad
                && p.ee_position.distance_xy(over) <= radius_m
                && p.ee_position.z > over.z
        })
}

/// `observation` shows `object` let go somewhere other than `place`: the gripper at or above
/// [`GRIPPER_RELEASED`], the object's keypoint further than `held_radius_m` from the end effector
/// and further than `radius_m` from `place` in the table plane. A place stage seeing this has
/// failed: the object must be picked again ([`Memory::retreat`]).
pub fn let_go_elsewhere(
    observation: &Observation,
    object: &str,
    place: &Vec3,
    radius_m: f64,
    held_radius_m: f64,
) -> bool {
    let p = &observation.proprio;
    observation.keypoint(object).is_some_and(|k| {
        p.gripper >= GRIPPER_RELEASED
            && k.position.distance(&p.ee_position) > held_radius_m
            && k.position.distance_xy(place) > radius_m
    })
}

/// How far a handle at `position` has travelled from `closed` along the unit `axis`, metres.
pub fn travel(position: &Vec3, closed: &Vec3, axis: &Vec3) -> f64 {
    (position.x - closed.x) * axis.x
        + (position.y - closed.y) * axis.y
        + (position.z - closed.z) * axis.z
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Keypoint, Proprio, Stage, Steps, Target, TermKind, vec3};

    #[test]
    fn names_round_trip() {
        let skills = [
            Skill::Pick {
                object: "chocolate pudding".into(),
            },
            Skill::PickAgain {
                object: "red block".into(),
            },
            Skill::PlaceIn {
                object: "butter".into(),
                container: "plate 2".into(),
            },
            Skill::PlaceWhere {
                object: "popcorn".into(),
                other: "cream cheese".into(),
            },
            Skill::PutBack {
                object: "red block".into(),
                place: "pad 2".into(),
            },
            Skill::Lift {
                object: "green block".into(),
            },
            Skill::Pour { n: 3 },
            Skill::Press { n: 2 },
            Skill::Open {
                thing: "microwave".into(),
            },
            Skill::Close {
                thing: "microwave".into(),
            },
            Skill::Rest,
            Skill::Other("wave".into()),
        ];
        for skill in skills {
            assert_eq!(Skill::parse(&skill.name()), skill, "{}", skill.name());
        }
        assert_eq!(
            Skill::parse("place tomato sauce in bowl drainer").object(),
            Some("tomato sauce")
        );
        assert_eq!(Skill::parse("pour x"), Skill::Other("pour x".into()));
        assert_eq!(
            Skill::parse("pick red block again").name(),
            "pick red block again"
        );
    }

    #[test]
    fn skill_stages_carry_name_instruction_and_question() {
        let s: Stage = skill_stage(&Skill::PlaceIn {
            object: "butter".into(),
            container: "basket".into(),
        })
        .into();
        assert_eq!(s.name, "place butter in basket");
        assert_eq!(s.instruction, s.name);
        assert_eq!(
            s.verify.question.as_deref(),
            Some("Is the butter in the basket?")
        );
        let m = Memory::new([s]);
        assert_eq!(
            m.skill(),
            Some(Skill::PlaceIn {
                object: "butter".into(),
                container: "basket".into()
            })
        );
        assert_eq!(
            Skill::Press { n: 1 }.question().as_deref(),
            Some("Has the button been pressed at least once so far?")
        );
        let t = reach_above(vec3(0.2, 0.1, 0.02), 0.04);
        assert_eq!(t.steps, Steps::All);
        let TermKind::Reach(Target::Point(p)) = t.kind else {
            panic!("a point reach")
        };
        assert!((p.z - 0.06).abs() < 1e-12);
    }

    fn sample(ee: Vec3, gripper: f64, roll: f64) -> Proprio {
        Proprio {
            joints_rad: vec![0.0, 0.0, 0.0, 0.0, roll],
            ee_position: ee,
            gripper,
        }
    }

    fn evidence(proprio: Vec<Proprio>, keypoints: Vec<(&str, Vec3, bool)>) -> Evidence {
        Evidence {
            step: 1,
            proprio,
            chunks: vec![],
            keypoints: keypoints
                .into_iter()
                .map(|(name, position, visible)| Keypoint {
                    name: name.into(),
                    position,
                    visible,
                    confidence: 1.0,
                })
                .collect(),
            vlm: None,
        }
    }

    #[test]
    fn declared_rules_keep_perceived_positions_out_of_their_proprio_part() {
        use crate::{CheckSource, rule_parts, source};
        let obs = |ee: Vec3, gripper: f64| Observation {
            step: 1,
            time_s: 0.0,
            proprio: sample(ee, gripper, 0.0),
            keypoints: vec![],
            cue: None,
        };
        let mut m = Memory::new([skill_stage(&Skill::Pick {
            object: "butter".into(),
        })
        .build()]);
        let grasp = vec3(0.2, 0.1, 0.02);
        m.track_grasp(&obs(grasp.raised(0.05), 0.9));
        assert_eq!(m.jaw_shut_at(), None, "open: no grasp on");
        let rule = holding_rule("butter", m.jaw_shut_at().as_ref(), 0.03, 0.035);
        let lifted = sample(grasp.raised(0.05), 0.1, 0.0);
        assert_eq!(
            rule_parts(&rule, &lifted, &[]).0,
            Some(false),
            "no grasp seen yet: the proprio part cannot hold"
        );
        m.track_grasp(&obs(grasp, 0.1));
        assert_eq!(m.jaw_shut_at(), Some(grasp), "shut here");
        m.track_grasp(&obs(grasp.raised(0.05), 0.1));
        assert_eq!(m.jaw_shut_at(), Some(grasp), "still the grasp pose");
        let rule = holding_rule("butter", m.jaw_shut_at().as_ref(), 0.03, 0.035);
        // The proprio part is decided by the arm alone, with no keypoint reported at all.
        assert_eq!(rule_parts(&rule, &lifted, &[]), (Some(true), Some(false)));
        let low = sample(grasp.raised(0.01), 0.1, 0.0);
        assert_eq!(rule_parts(&rule, &low, &[]).0, Some(false), "not lifted");
        let butter = Keypoint {
            name: "butter".into(),
            position: grasp.raised(0.05),
            visible: true,
            confidence: 1.0,
        };
        assert_eq!(
            rule_parts(&rule, &lifted, &[butter]),
            (Some(true), Some(true))
        );
        m.track_grasp(&obs(grasp, 0.9));
        assert_eq!(m.jaw_shut_at(), None, "let go");

        let place = released_at_rule(Some("basket"), 0.04, 0.04);
        let no_keypoint = released_at_rule(None, 0.04, 0.025);
        for rule in [&rule, &place, &no_keypoint] {
            for c in rule.iter() {
                if let ProprioCheck::EeNear(via) = c {
                    assert!(
                        matches!(via.target, Target::Keypoint(_)),
                        "a distance to a point is perception's and must name its keypoint: {c:?}"
                    );
                    assert_eq!(source(c), CheckSource::Perception);
                }
            }
        }
        let open = sample(vec3(0.3, -0.2, 0.1), 0.9, 0.0);
        assert_eq!(rule_parts(&place, &open, &[]), (Some(true), Some(false)));
        assert_eq!(rule_parts(&no_keypoint, &open, &[]), (Some(true), None));
    }

    #[test]
    fn holding_needs_a_shut_jaw_a_near_object_and_a_lift() {
        let rest = vec3(0.2, 0.1, 0.015);
        let lifted = vec3(0.2, 0.1, 0.06);
        let held = evidence(
            vec![sample(lifted.raised(0.005), 0.1, 0.0)],
            vec![("butter", lifted, true)],
        );
        assert!(holding(&held, "butter", &rest, 0.02, 0.035));
        // Shut at the grasp pose but the butter did not come up: a failed grasp.
        let failed = evidence(
            vec![sample(rest.raised(0.05), 0.1, 0.0)],
            vec![("butter", rest, true)],
        );
        assert!(!holding(&failed, "butter", &rest, 0.02, 0.035));
        let open = evidence(
            vec![sample(lifted, 0.9, 0.0)],
            vec![("butter", lifted, true)],
        );
        assert!(!holding(&open, "butter", &rest, 0.02, 0.035));
        assert!(!holding(&held, "popcorn", &rest, 0.02, 0.035));
    }

    #[test]
    fn placement_rules_read_the_object_keypoint() {
        let basket = vec3(0.21, -0.1, 0.06);
        let dropped = evidence(
            vec![sample(vec3(0.21, -0.1, 0.1), 0.8, 0.0)],
            vec![("butter", vec3(0.23, -0.08, 0.05), false)],
        );
        assert!(released_in(&dropped, "butter", &basket, 0.045));
        assert!(!released_in(
            &dropped,
            "butter",
            &vec3(0.21, 0.1, 0.06),
            0.045
        ));
        let spot = vec3(0.18, 0.06, 0.02);
        let on_table = evidence(
            vec![sample(vec3(0.18, 0.06, 0.1), 0.8, 0.0)],
            vec![("popcorn", vec3(0.19, 0.065, 0.02), true)],
        );
        assert!(resting_near(&on_table, "popcorn", &spot, 0.025, 0.01));
        assert!(!resting_near(&on_table, "popcorn", &spot, 0.005, 0.01));
        let hovering = evidence(
            vec![sample(vec3(0.18, 0.06, 0.1), 0.8, 0.0)],
            vec![("popcorn", vec3(0.18, 0.06, 0.09), true)],
        );
        assert!(!resting_near(&hovering, "popcorn", &spot, 0.025, 0.01));
    }

    #[test]
    fn presses_and_pours_scan_the_window() {
        let top = vec3(0.22, 0.0, 0.03);
        let down = evidence(
            vec![
                sample(vec3(0.22, 0.0, 0.05), 0.0, 0.0),
                sample(vec3(0.22, 0.005, 0.015), 0.0, 0.0),
                sample(vec3(0.22, 0.0, 0.04), 0.0, 0.0),
            ],
            vec![],
        );
        assert!(pressed(&down, &top, 0.01, 0.02));
        assert!(!pressed(&down, &top.raised(-0.02), 0.01, 0.02));
        let over = vec3(0.235, 0.0, 0.03);
        let tip = |roll: f64| sample(vec3(0.24, 0.0, 0.11), 0.0, roll);
        assert!(tipped(
            &evidence(vec![tip(1.2), tip(1.3)], vec![]),
            0.0,
            1.0,
            &over,
            0.055
        ));
        assert!(!tipped(
            &evidence(vec![tip(0.9), tip(1.3)], vec![]),
            0.0,
            1.0,
            &over,
            0.055
        ));
        assert!(!tipped(&evidence(vec![], vec![]), 0.0, 1.0, &over, 0.055));
        assert!(!tipped(
            &evidence(vec![tip(1.3)], vec![]),
            0.0,
            1.0,
            &vec3(0.1, 0.1, 0.0),
            0.055
        ));
        let obs = Observation {
            step: 3,
            time_s: 0.1,
            proprio: sample(vec3(0.2, 0.0, 0.12), 0.9, 0.0),
            keypoints: down.keypoints.clone(),
            cue: None,
        };
        let mut obs = obs;
        obs.keypoints.push(Keypoint {
            name: "butter".into(),
            position: vec3(0.2, 0.05, 0.015),
            visible: true,
            confidence: 1.0,
        });
        let basket = vec3(0.21, -0.1, 0.06);
        assert!(let_go_elsewhere(&obs, "butter", &basket, 0.06, 0.035));
        assert!(!let_go_elsewhere(
            &obs,
            "butter",
            &vec3(0.2, 0.06, 0.06),
            0.06,
            0.035
        ));
        obs.proprio.gripper = 0.1;
        assert!(
            !let_go_elsewhere(&obs, "butter", &basket, 0.06, 0.035),
            "still shut"
        );
        let closed = vec3(0.22, -0.065, 0.07);
        let axis = vec3(0.0, 1.0, 0.0);
        assert!((travel(&vec3(0.22, 0.0, 0.07), &closed, &axis) - 0.065).abs() < 1e-12);
    }
}
