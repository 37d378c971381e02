//! How many bytes a value a program returned holds on the host: the value itself, every string's
//! bytes and every list entry (its size as the host stores it, plus what the entry owns). The
//! per-list and per-string caps bound each part; [`crate::Limits::max_value_bytes`] bounds this
//! sum, so a memory of 1700 stages, each within every cap, cannot make the host hold 14 MB per step.

use std::mem::size_of;

/// Bytes a value holds on the host.
pub(crate) trait Footprint {
    /// Bytes it owns outside its own `size_of` (strings' and lists' buffers).
    fn owned(&self) -> usize;

    /// Bytes in all: itself and what it owns.
    fn footprint(&self) -> usize
    where
        Self: Sized,
    {
        size_of::<Self>().saturating_add(self.owned())
    }
}

impl Footprint for String {
    fn owned(&self) -> usize {
        self.len()
    }
}

impl<T: Footprint> Footprint for Vec<T> {
    fn owned(&self) -> usize {
        self.iter()
            .fold(self.len().saturating_mul(size_of::<T>()), |sum, x| {
                sum.saturating_add(x.owned())
            })
    }
}

impl<T: Footprint> Footprint for Option<T> {
    fn owned(&self) -> usize {
        self.as_ref().map_or(0, Footprint::owned)
    }
}

impl Footprint for f64 {
    fn owned(&self) -> usize {
        0
    }
}

impl<T: Footprint> Footprint for Result<T, String> {
    fn owned(&self) -> usize {
        match self {
            Ok(x) => x.owned(),
            Err(e) => e.owned(),
        }
    }
}

impl<T: Footprint> Footprint for (T,) {
    fn owned(&self) -> usize {
        self.0.owned()
    }
}

/// The host's types (every version's values are converted to them inside the call, before they
/// are charged and checked).
macro_rules! footprints {
    ($($version:ident),*) => {$(
        mod $version {
            use super::Footprint;
            use crate::types::{
                Binding, Constraint, Counter, Judgment, Latch, Memory, ProprioCheck, RewardValue,
                Stage, Target, Term, TermKind, Value, Vec3,
            };

            impl Footprint for Vec3 {
                fn owned(&self) -> usize {
                    0
                }
            }

            impl Footprint for Target {
                fn owned(&self) -> usize {
                    match self {
                        Target::Point(_) => 0,
                        Target::Keypoint(name) => name.owned(),
                    }
                }
            }

            impl Footprint for Term {
                fn owned(&self) -> usize {
                    match &self.kind {
                        TermKind::Reach(t) => t.owned(),
                        TermKind::ViaPoint(v) => v.target.owned(),
                        TermKind::Avoid(s) => s.center.owned(),
                        TermKind::KeepAbove(_) | TermKind::Gripper(_) => 0,
                    }
                }
            }

            impl Footprint for Constraint {
                fn owned(&self) -> usize {
                    let custom = self
                        .custom
                        .as_ref()
                        .map_or(0, |c| c.key.owned().saturating_add(c.params.owned()));
                    self.terms.owned().saturating_add(custom)
                }
            }

            impl Footprint for ProprioCheck {
                fn owned(&self) -> usize {
                    match self {
                        ProprioCheck::EeNear(via) => via.target.owned(),
                        _ => 0,
                    }
                }
            }

            impl Footprint for Stage {
                fn owned(&self) -> usize {
                    [
                        self.name.owned(),
                        self.instruction.owned(),
                        self.constraint.owned(),
                        self.verify.question.owned(),
                        self.verify.rule.owned(),
                    ]
                    .into_iter()
                    .fold(0, usize::saturating_add)
                }
            }

            impl Footprint for Binding {
                fn owned(&self) -> usize {
                    let value = match &self.value {
                        Value::Text(t) => t.owned(),
                        Value::Number(_) | Value::Point(_) => 0,
                    };
                    self.name.owned().saturating_add(value)
                }
            }

            impl Footprint for Counter {
                fn owned(&self) -> usize {
                    self.name.owned()
                }
            }

            impl Footprint for Latch {
                fn owned(&self) -> usize {
                    self.name.owned()
                }
            }

            impl Footprint for Memory {
                fn owned(&self) -> usize {
                    [
                        self.plan.owned(),
                        self.bindings.owned(),
                        self.counters.owned(),
                        self.latches.owned(),
                    ]
                    .into_iter()
                    .fold(0, usize::saturating_add)
                }
            }

            impl Footprint for Judgment {
                fn owned(&self) -> usize {
                    self.reason.owned()
                }
            }

            impl Footprint for RewardValue {
                fn owned(&self) -> usize {
                    self.grad_ee
                        .owned()
                        .saturating_add(self.grad_gripper.owned())
                }
            }
        }
    )*};
}

footprints!(host);

impl Footprint for crate::versions::Next {
    fn owned(&self) -> usize {
        match self {
            crate::versions::Next::Whole(m) => m.owned(),
            crate::versions::Next::Patch(p) => p.owned(),
        }
    }
}

impl Footprint for crate::types::MemoryPatch {
    fn owned(&self) -> usize {
        [
            self.plan.owned(),
            self.bindings.owned(),
            self.counters.owned(),
            self.latches.owned(),
        ]
        .into_iter()
        .fold(0, usize::saturating_add)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{Constraint, Counter, Memory, RewardValue, Stage, Vec3, Verification};

    #[test]
    fn strings_and_list_entries_are_counted() {
        let stage = |name: &str| Stage {
            name: name.into(),
            instruction: "ab".into(),
            constraint: Constraint {
                terms: vec![],
                custom: None,
            },
            verify: Verification {
                question: Some("done?".into()),
                rule: vec![],
                k: 1,
                w: 1,
            },
        };
        let memory = Memory {
            plan: vec![stage("x"), stage("yyyy")],
            active: 0,
            bindings: vec![],
            counters: vec![Counter {
                name: "n".into(),
                value: 1,
            }],
            latches: vec![],
        };
        let stages = 2 * size_of::<Stage>() + (1 + 2 + 5) + (4 + 2 + 5);
        let counters = size_of::<Counter>() + 1;
        assert_eq!(memory.footprint(), size_of::<Memory>() + stages + counters);
        let grad = vec![
            Vec3 {
                x: 0.0,
                y: 0.0,
                z: 0.0
            };
            3
        ];
        let reward = RewardValue {
            value: 0.0,
            grad_ee: grad,
            grad_gripper: vec![0.0; 3],
        };
        assert_eq!(reward.owned(), 3 * size_of::<Vec3>() + 3 * size_of::<f64>());
    }
}
