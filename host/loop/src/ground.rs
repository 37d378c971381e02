//! Grounding (the paper's Gamma): a program's symbolic constraint, as the interface carries it,
//! becomes the policy crate's numeric one. Keypoint targets are resolved to positions in the
//! current observation; a name perception does not ground is an error naming it (the sandbox
//! already refused unknown names in `select`; this guards constraints from anywhere else, such as a
//! replayed trace).

use hymes_policy::constraint as native;
use hymes_runtime::types::{self as wit, Keypoint};
use nalgebra::Vector3;

/// A target that cannot be grounded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("cannot ground keypoint {name:?}: perception reports no such point")]
pub struct GroundError {
    pub name: String,
}

fn point(p: &wit::Vec3) -> Vector3<f64> {
    Vector3::new(p.x, p.y, p.z)
}

fn target(t: &wit::Target, keypoints: &[Keypoint]) -> Result<Vector3<f64>, GroundError> {
    match t {
        wit::Target::Point(p) => Ok(point(p)),
        wit::Target::Keypoint(name) => keypoints
            .iter()
            .find(|k| &k.name == name)
            .map(|k| point(&k.position))
            .ok_or_else(|| GroundError { name: name.clone() }),
    }
}

fn steps(s: &wit::Steps) -> native::Steps {
    match *s {
        wit::Steps::All => native::Steps::All,
        wit::Steps::Last => native::Steps::Last,
        wit::Steps::First(n) => native::Steps::First(n),
        wit::Steps::Range(r) => native::Steps::Range {
            start: r.start,
            end: r.end,
        },
    }
}

/// The native constraint for `constraint`, with keypoints taken from `keypoints`.
pub fn ground(
    constraint: &wit::Constraint,
    keypoints: &[Keypoint],
) -> Result<native::Constraint, GroundError> {
    let mut terms = Vec::with_capacity(constraint.terms.len());
    for term in &constraint.terms {
        let kind = match &term.kind {
            wit::TermKind::Reach(t) => native::TermKind::Reach {
                target: target(t, keypoints)?,
            },
            wit::TermKind::ViaPoint(v) => native::TermKind::ViaPoint {
                target: target(&v.target, keypoints)?,
                radius_m: v.radius_m,
            },
            wit::TermKind::KeepAbove(h) => native::TermKind::KeepAbove { height_m: *h },
            wit::TermKind::Avoid(s) => native::TermKind::Avoid {
                center: target(&s.center, keypoints)?,
                radius_m: s.radius_m,
            },
            wit::TermKind::Gripper(g) => native::TermKind::Gripper(match g {
                wit::GripperState::Open => native::GripperState::Open,
                wit::GripperState::Closed => native::GripperState::Closed,
            }),
        };
        terms.push(native::Term {
            kind,
            weight: term.weight,
            steps: steps(&term.steps),
        });
    }
    let custom = constraint.custom.as_ref().map(|c| native::CustomReward {
        key: c.key.clone(),
        params: c.params.clone(),
        weight: c.weight,
    });
    Ok(native::Constraint { terms, custom })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kp(name: &str, x: f64) -> Keypoint {
        Keypoint {
            name: name.into(),
            position: wit::Vec3 { x, y: 0.1, z: 0.02 },
            visible: true,
            confidence: 1.0,
        }
    }

    fn term(kind: wit::TermKind, steps: wit::Steps) -> wit::Term {
        wit::Term {
            kind,
            weight: 0.5,
            steps,
        }
    }

    #[test]
    fn every_term_kind_grounds() {
        let keypoints = [kp("butter", 0.2), kp("plate 2", 0.3)];
        let c = wit::Constraint {
            terms: vec![
                term(
                    wit::TermKind::Reach(wit::Target::Keypoint("butter".into())),
                    wit::Steps::Last,
                ),
                term(
                    wit::TermKind::ViaPoint(wit::Via {
                        target: wit::Target::Keypoint("plate 2".into()),
                        radius_m: 0.02,
                    }),
                    wit::Steps::First(4),
                ),
                term(wit::TermKind::KeepAbove(0.05), wit::Steps::All),
                term(
                    wit::TermKind::Avoid(wit::Sphere {
                        center: wit::Target::Point(wit::Vec3 {
                            x: 0.1,
                            y: 0.0,
                            z: 0.1,
                        }),
                        radius_m: 0.03,
                    }),
                    wit::Steps::Range(wit::StepRange { start: 1, end: 3 }),
                ),
                term(
                    wit::TermKind::Gripper(wit::GripperState::Closed),
                    wit::Steps::Last,
                ),
            ],
            custom: Some(wit::ProgramReward {
                key: "pour".into(),
                params: vec![1.0],
                weight: 2.0,
            }),
        };
        let n = ground(&c, &keypoints).unwrap();
        assert_eq!(n.terms.len(), 5);
        assert_eq!(
            n.terms[0].kind,
            native::TermKind::Reach {
                target: Vector3::new(0.2, 0.1, 0.02)
            }
        );
        assert_eq!(n.terms[0].steps, native::Steps::Last);
        assert_eq!(n.terms[0].weight, 0.5);
        assert_eq!(
            n.terms[1].kind,
            native::TermKind::ViaPoint {
                target: Vector3::new(0.3, 0.1, 0.02),
                radius_m: 0.02
            }
        );
        assert_eq!(n.terms[1].steps, native::Steps::First(4));
        assert_eq!(
            n.terms[2].kind,
            native::TermKind::KeepAbove { height_m: 0.05 }
        );
        assert_eq!(n.terms[3].steps, native::Steps::Range { start: 1, end: 3 });
        assert_eq!(
            n.terms[4].kind,
            native::TermKind::Gripper(native::GripperState::Closed)
        );
        assert_eq!(n.custom.unwrap().key, "pour");
    }

    #[test]
    fn an_ungrounded_keypoint_is_an_error_naming_it() {
        let c = wit::Constraint {
            terms: vec![term(
                wit::TermKind::Reach(wit::Target::Keypoint("drawer 4".into())),
                wit::Steps::Last,
            )],
            custom: None,
        };
        assert_eq!(
            ground(&c, &[kp("butter", 0.2)]),
            Err(GroundError {
                name: "drawer 4".into()
            })
        );
    }
}
