//! Verification helpers: proprioceptive checks, the per-query judgment d_r and the k-of-w vote.

use crate::{Evidence, Judgment, Keypoint, Proprio, ProprioCheck, Target, Vec3, Verification, Via};

/// Gripper opening at or below `max` (0 closed .. 1 open).
pub fn gripper_below(max: f64) -> ProprioCheck {
    ProprioCheck::GripperBelow(max)
}

/// Gripper opening at or above `min`.
pub fn gripper_above(min: f64) -> ProprioCheck {
    ProprioCheck::GripperAbove(min)
}

/// End effector within `radius_m` of `target`.
pub fn ee_near(target: impl Into<Target>, radius_m: f64) -> ProprioCheck {
    ProprioCheck::EeNear(Via {
        target: target.into(),
        radius_m,
    })
}

/// End effector at or below `height_m`.
pub fn ee_below(height_m: f64) -> ProprioCheck {
    ProprioCheck::EeBelow(height_m)
}

/// End effector at or above `height_m`.
pub fn ee_above(height_m: f64) -> ProprioCheck {
    ProprioCheck::EeAbove(height_m)
}

/// The keypoint called `name`, if perception grounded one.
pub fn keypoint<'a>(keypoints: &'a [Keypoint], name: &str) -> Option<&'a Keypoint> {
    keypoints.iter().find(|k| k.name == name)
}

fn distance(a: &Vec3, b: &Vec3) -> f64 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2) + (a.z - b.z).powi(2)).sqrt()
}

/// Evaluate one check on a proprioception sample. A check against an unknown keypoint fails.
pub fn check(check: &ProprioCheck, proprio: &Proprio, keypoints: &[Keypoint]) -> bool {
    let ee = &proprio.ee_position;
    match check {
        ProprioCheck::GripperBelow(max) => proprio.gripper <= *max,
        ProprioCheck::GripperAbove(min) => proprio.gripper >= *min,
        ProprioCheck::EeBelow(h) => ee.z <= *h,
        ProprioCheck::EeAbove(h) => ee.z >= *h,
        ProprioCheck::EeNear(via) => {
            let target = match &via.target {
                Target::Point(p) => Some(*p),
                Target::Keypoint(name) => keypoint(keypoints, name).map(|k| k.position),
            };
            target.is_some_and(|t| distance(ee, &t) <= via.radius_m)
        }
    }
}

/// The PACE source a check is evidence of (EVALUATION.md rule 1): the robot's own sensing (the
/// gripper, the end effector against fixed heights and points) or perception (the end effector
/// against a keypoint). The host splits a stage's declared rule the same way for PACE's ablation
/// arms (`--pace proprio-only` judges the proprio part alone), so a fixed point a program took
/// from perception must not be declared: it would pass for proprioception.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CheckSource {
    Proprio,
    Perception,
}

/// Which source `check` is evidence of.
pub fn source(check: &ProprioCheck) -> CheckSource {
    match check {
        ProprioCheck::EeNear(Via {
            target: Target::Keypoint(_),
            ..
        }) => CheckSource::Perception,
        _ => CheckSource::Proprio,
    }
}

/// A rule's proprio and perception parts on one sample: each the AND of that source's checks,
/// `None` when the rule has none of that kind (the host's split, for a program's own tests).
pub fn rule_parts(
    rule: &[ProprioCheck],
    proprio: &Proprio,
    keypoints: &[Keypoint],
) -> (Option<bool>, Option<bool>) {
    let part = |want: CheckSource| {
        rule.iter()
            .filter(|c| source(c) == want)
            .map(|c| check(c, proprio, keypoints))
            .reduce(|a, b| a && b)
    };
    (part(CheckSource::Proprio), part(CheckSource::Perception))
}

/// The standard judgment d_r = e_prop OR e_vlm (paper eq. 10). e_prop holds when the rule is
/// non-empty and every check holds on the latest proprioception; e_vlm when the VLM said done.
pub fn judge(verification: &Verification, evidence: &Evidence) -> Judgment {
    let proprio = match evidence.proprio.last() {
        Some(latest) if !verification.rule.is_empty() => verification
            .rule
            .iter()
            .all(|c| check(c, latest, &evidence.keypoints)),
        _ => false,
    };
    let vlm = evidence.vlm.as_ref().is_some_and(|v| v.done);
    let reason = match (proprio, vlm) {
        (true, true) => "proprioception and VLM agree",
        (true, false) => "proprioceptive rule holds",
        (false, true) => "VLM judged done",
        (false, false) => "no evidence of completion",
    };
    Judgment {
        done: proprio || vlm,
        proprio,
        reason: reason.into(),
    }
}

/// The judgment d_r = e_prop OR e_vlm for a rule the program evaluated itself: `rule` is e_prop,
/// the VLM's verdict in `evidence` (if any) is e_vlm; `what` names the rule in the reason.
pub fn judge_rule(rule: bool, evidence: &Evidence, what: &str) -> Judgment {
    let vlm = evidence.vlm.as_ref().is_some_and(|v| v.done);
    let reason = match (rule, vlm) {
        (true, true) => format!("{what}; the VLM agrees"),
        (true, false) => what.to_string(),
        (false, true) => "VLM judged done".to_string(),
        (false, false) => format!("not yet: {what}"),
    };
    Judgment {
        done: rule || vlm,
        proprio: rule,
        reason,
    }
}

/// [`judge_rule`], trusting the VLM's "done" only when its confidence is at least
/// `min_confidence`: a VLM asked about something it cannot see (occluded) answers with a guess at
/// a low confidence, and a guess is no evidence of completion.
pub fn judge_confident(
    rule: bool,
    evidence: &Evidence,
    what: &str,
    min_confidence: f32,
) -> Judgment {
    let mut trusted = evidence.clone();
    trusted.vlm = trusted.vlm.filter(|v| v.confidence >= min_confidence);
    judge_rule(rule, &trusted, what)
}

/// [`judge_confident`], but with the VLM not asked about `object` while perception sees it in the
/// window's evidence: where the detector reports the object visible, the program's rule on its
/// keypoint already judges what the camera shows (held and lifted, or not), and a confident VLM
/// "done" against it is the VLM's error (its errors run in streaks, so three of five windows can
/// agree on one). The VLM's verdict counts where perception cannot judge: the object hidden (in
/// the jaw, in a closed container) or not reported.
pub fn judge_unless_seen(
    rule: bool,
    evidence: &Evidence,
    what: &str,
    min_confidence: f32,
    object: &str,
) -> Judgment {
    let seen = evidence.keypoint(object).is_some_and(|k| k.visible);
    let min = if seen { f32::INFINITY } else { min_confidence };
    judge_confident(rule, evidence, what, min)
}

/// The k-of-w vote (paper eq. 11): true when at least `k` of the last `w` judgments are true.
/// With fewer than `w` judgments so far, the ones present are counted.
pub fn vote(k: u32, w: u32, judgments: &[bool]) -> bool {
    let start = judgments.len().saturating_sub(w as usize);
    let yes = judgments[start..].iter().filter(|d| **d).count();
    yes >= k as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{VlmVerdict, vec3};

    fn proprio(z: f64, gripper: f64) -> Proprio {
        Proprio {
            joints_rad: vec![0.0; 5],
            ee_position: vec3(0.2, 0.0, z),
            gripper,
        }
    }

    #[test]
    fn vote_counts_only_the_last_w() {
        assert!(!vote(3, 5, &[true, true]));
        assert!(vote(3, 5, &[true, false, true, false, true]));
        // Three old yes votes slid out of the window.
        assert!(!vote(
            3,
            5,
            &[true, true, true, false, false, false, false, true]
        ));
        assert!(vote(1, 1, &[false, true]));
        assert!(!vote(1, 1, &[true, false]));
    }

    #[test]
    fn checks_read_proprioception_and_keypoints() {
        let p = proprio(0.02, 0.1);
        let kps = [Keypoint {
            name: "button".into(),
            position: vec3(0.21, 0.0, 0.02),
            visible: true,
            confidence: 1.0,
        }];
        assert!(check(&ee_below(0.03), &p, &kps));
        assert!(!check(&ee_above(0.03), &p, &kps));
        assert!(check(&gripper_below(0.2), &p, &kps));
        assert!(!check(&gripper_above(0.2), &p, &kps));
        assert!(check(&ee_near("button", 0.02), &p, &kps));
        assert!(!check(&ee_near("button", 0.005), &p, &kps));
        assert!(!check(&ee_near("missing", 1.0), &p, &kps));
    }

    #[test]
    fn judgment_is_proprio_or_vlm() {
        let v = Verification {
            question: Some("done?".into()),
            rule: vec![ee_below(0.03)],
            k: 3,
            w: 5,
        };
        let mut e = Evidence {
            step: 4,
            proprio: vec![proprio(0.1, 1.0)],
            chunks: vec![],
            keypoints: vec![],
            vlm: None,
        };
        assert!(!judge(&v, &e).done);
        e.vlm = Some(VlmVerdict {
            question: "done?".into(),
            asked_at: 1,
            done: true,
            confidence: 0.9,
        });
        assert_eq!(e.vlm_age(), Some(3), "asked at step 1, judged at step 4");
        let j = judge(&v, &e);
        assert!(j.done && !j.proprio);
        e.vlm = None;
        e.proprio.push(proprio(0.01, 1.0));
        let j = judge(&v, &e);
        assert!(j.done && j.proprio);
        let own = judge_rule(false, &e, "bottle tipped");
        assert!(!own.done && !own.proprio && own.reason == "not yet: bottle tipped");
        let own = judge_rule(true, &e, "bottle tipped");
        assert!(own.done && own.proprio);
        e.vlm = Some(VlmVerdict {
            question: "done?".into(),
            asked_at: 4,
            done: true,
            confidence: 0.2,
        });
        assert!(
            judge_rule(false, &e, "x").done,
            "judge_rule trusts any verdict"
        );
        assert!(
            !judge_confident(false, &e, "x", 0.5).done,
            "a low-confidence guess"
        );
        assert!(judge_confident(false, &e, "x", 0.1).done);
        e.vlm = None;
        // An empty rule never counts as proprioceptive evidence.
        let none = Verification { rule: vec![], ..v };
        assert!(!judge(&none, &e).proprio);
    }
}
