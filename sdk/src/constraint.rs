//! Constraint constructors: `reach("butter").last()`, `keep_above(0.05).weight(0.5)`, and sums.

use crate::{
    Constraint, GripperState, Sphere, StepRange, Steps, Target, Term, TermKind, Vec3, Via,
};

/// A point in the robot base frame, metres.
pub fn vec3(x: f64, y: f64, z: f64) -> Vec3 {
    Vec3 { x, y, z }
}

impl From<&str> for Target {
    /// A keypoint the host grounds by name.
    fn from(name: &str) -> Self {
        Target::Keypoint(name.to_string())
    }
}

impl From<String> for Target {
    fn from(name: String) -> Self {
        Target::Keypoint(name)
    }
}

impl From<Vec3> for Target {
    fn from(point: Vec3) -> Self {
        Target::Point(point)
    }
}

fn term(kind: TermKind) -> Term {
    Term {
        kind,
        weight: 1.0,
        steps: Steps::All,
    }
}

/// R = -||ee - target||^2 (paper eq. 7). Applies to all steps until narrowed with [`Term::last`].
pub fn reach(target: impl Into<Target>) -> Term {
    term(TermKind::Reach(target.into()))
}

/// Pass within `radius_m` of `target` somewhere in the chunk.
pub fn via(target: impl Into<Target>, radius_m: f64) -> Term {
    term(TermKind::ViaPoint(Via {
        target: target.into(),
        radius_m,
    }))
}

/// Keep the end effector above `height_m`.
pub fn keep_above(height_m: f64) -> Term {
    term(TermKind::KeepAbove(height_m))
}

/// Stay out of a sphere of `radius_m` around `center`.
pub fn avoid(center: impl Into<Target>, radius_m: f64) -> Term {
    term(TermKind::Avoid(Sphere {
        center: center.into(),
        radius_m,
    }))
}

/// Hold the gripper open or closed.
pub fn gripper(state: GripperState) -> Term {
    term(TermKind::Gripper(state))
}

impl Term {
    /// Scale this term; weights must be finite and non-negative.
    pub fn weight(mut self, weight: f64) -> Self {
        self.weight = weight;
        self
    }

    /// Apply only to the chunk's last step (the paper's terminal end effector).
    pub fn last(mut self) -> Self {
        self.steps = Steps::Last;
        self
    }

    /// Apply only to the first `n` steps (VLS guides the first H = 10).
    pub fn first(mut self, n: u32) -> Self {
        self.steps = Steps::First(n);
        self
    }

    /// Apply to steps `start..end`.
    pub fn steps(mut self, start: u32, end: u32) -> Self {
        self.steps = Steps::Range(StepRange { start, end });
        self
    }

    /// This term and another, summed.
    pub fn and(self, other: Term) -> Constraint {
        Constraint {
            terms: vec![self, other],
            custom: None,
        }
    }
}

impl From<Term> for Constraint {
    fn from(term: Term) -> Self {
        Constraint {
            terms: vec![term],
            custom: None,
        }
    }
}

impl Constraint {
    /// No steering: the policy acts on its own.
    pub fn none() -> Self {
        Constraint {
            terms: Vec::new(),
            custom: None,
        }
    }

    /// The sum of these terms.
    pub fn sum(terms: impl IntoIterator<Item = Term>) -> Self {
        Constraint {
            terms: terms.into_iter().collect(),
            custom: None,
        }
    }

    /// Add a term to the sum.
    pub fn and(mut self, term: Term) -> Self {
        self.terms.push(term);
        self
    }

    /// Add the program's own reward (its `reward` export) under `key`, with parameters.
    pub fn with_reward(mut self, key: &str, params: Vec<f64>, weight: f64) -> Self {
        self.custom = Some(crate::bindings::hymes::program::types::ProgramReward {
            key: key.into(),
            params,
            weight,
        });
        self
    }

    /// Whether this constraint steers at all.
    pub fn is_none(&self) -> bool {
        self.terms.is_empty() && self.custom.is_none()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constructors_build_the_declared_terms() {
        let c = reach("butter")
            .last()
            .weight(2.0)
            .and(keep_above(0.05).first(10));
        assert_eq!(c.terms.len(), 2);
        assert_eq!(
            c.terms[0].kind,
            TermKind::Reach(Target::Keypoint("butter".into()))
        );
        assert_eq!(c.terms[0].steps, Steps::Last);
        assert_eq!(c.terms[0].weight, 2.0);
        assert_eq!(c.terms[1].steps, Steps::First(10));
        assert!(!c.is_none());
        assert!(Constraint::none().is_none());
        let r = Constraint::none().with_reward("pour", vec![1.0], 0.5);
        assert!(!r.is_none());
    }
}
