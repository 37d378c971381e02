//! Checks on everything a program returns: sizes within the caps (each list and string, and each
//! value in all), numbers finite and within the magnitudes the host computes with, indices in
//! range, keypoint targets grounded. A failed check names the field path and the reason.
//!
//! Magnitudes are host policy (the frozen interfaces say "finite"): a finite but huge number (a
//! weight of 1e308, a target at 1e30 m) overflows to infinity in the reward's gradient and freezes
//! the arm, so the host refuses it naming the field:
//!
//! | what                                                    | bound                  |
//! |---------------------------------------------------------|------------------------|
//! | a point's coordinates, heights, `ee-below`/`ee-above`    | within +-[`MAX_POSITION_M`] |
//! | radii (`via-point`, `avoid`, `ee-near`)                 | 0 ..= [`MAX_RADIUS_M`]  |
//! | weights (terms, program reward)                        | 0 ..= [`MAX_WEIGHT`]    |
//! | gripper thresholds, reward params, value and gradients  | within +-[`MAX_MAGNITUDE`] |

use crate::footprint::Footprint;
use crate::types::{
    Binding, Constraint, Counter, Keypoint, Latch, Memory, ProprioCheck, RewardValue, Stage, Steps,
    Target, TermKind, Value, Vec3,
};
use crate::{Limits, ProgramError};

/// Up to this many names, [`Check::unique`] compares pairs.
const SMALL_UNIQUE: usize = 32;

/// Largest vote window a stage may ask for.
pub const MAX_VOTE_WINDOW: u32 = 64;

/// Largest coordinate of a position a program gives (a target, a height), metres from the robot's
/// base: a box far larger than any arm's workspace (an SO-101 reaches about 0.4 m).
pub const MAX_POSITION_M: f64 = 10.0;

/// Largest radius a program gives, metres.
pub const MAX_RADIUS_M: f64 = 10.0;

/// Largest weight of a constraint term or a program reward.
pub const MAX_WEIGHT: f64 = 1e6;

/// Largest magnitude of any other number the host computes with (gripper thresholds, reward
/// parameters, a program reward's value and gradients).
pub const MAX_MAGNITUDE: f64 = 1e9;

/// Validates the output of one call.
pub(crate) struct Check<'a> {
    function: &'static str,
    limits: &'a Limits,
}

/// A field path such as `memory.plan[2].verify.rule[0]`, put together only when a check fails (a
/// check that passes allocates nothing: it runs on every call's output).
#[derive(Clone, Copy)]
pub(crate) enum Field<'a> {
    Name(&'a str),
    Child(&'a Field<'a>, &'a str),
    Index(&'a Field<'a>, usize),
}

impl Field<'_> {
    fn child<'b>(&'b self, name: &'b str) -> Field<'b> {
        Field::Child(self, name)
    }

    fn index(&self, i: usize) -> Field<'_> {
        Field::Index(self, i)
    }
}

impl std::fmt::Display for Field<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Field::Name(name) => f.write_str(name),
            Field::Child(parent, name) => write!(f, "{parent}.{name}"),
            Field::Index(parent, i) => write!(f, "{parent}[{i}]"),
        }
    }
}

impl<'a> Check<'a> {
    pub(crate) fn new(function: &'static str, limits: &'a Limits) -> Self {
        Check { function, limits }
    }

    fn fail(&self, field: &Field<'_>, reason: impl Into<String>) -> ProgramError {
        ProgramError::InvalidOutput {
            function: self.function,
            field: field.to_string(),
            reason: reason.into(),
        }
    }

    fn len(&self, field: &Field<'_>, len: usize) -> Result<(), ProgramError> {
        if len > self.limits.max_list_len {
            return Err(self.fail(
                field,
                format!(
                    "{len} entries, more than the cap of {}",
                    self.limits.max_list_len
                ),
            ));
        }
        Ok(())
    }

    fn text_at(&self, field: &Field<'_>, text: &str) -> Result<(), ProgramError> {
        if text.len() > self.limits.max_string_len {
            return Err(self.fail(
                field,
                format!(
                    "{} bytes, more than the cap of {}",
                    text.len(),
                    self.limits.max_string_len
                ),
            ));
        }
        Ok(())
    }

    pub(crate) fn text(&self, field: &str, text: &str) -> Result<(), ProgramError> {
        self.text_at(&Field::Name(field), text)
    }

    fn finite(&self, field: &Field<'_>, x: f64) -> Result<(), ProgramError> {
        if !x.is_finite() {
            return Err(self.fail(field, format!("{x} is not a finite number")));
        }
        Ok(())
    }

    fn non_negative(&self, field: &Field<'_>, x: f64) -> Result<(), ProgramError> {
        self.finite(field, x)?;
        if x < 0.0 {
            return Err(self.fail(field, format!("{x} is negative")));
        }
        Ok(())
    }

    /// Finite and within `-bound..=bound`; `what` says what the bound is.
    fn within(
        &self,
        field: &Field<'_>,
        x: f64,
        bound: f64,
        what: &str,
    ) -> Result<(), ProgramError> {
        self.finite(field, x)?;
        if x.abs() > bound {
            return Err(self.fail(
                field,
                format!("{x:e} is beyond the {what} bound of {bound:e}"),
            ));
        }
        Ok(())
    }

    /// Finite, non-negative and at most `bound`.
    fn up_to(&self, field: &Field<'_>, x: f64, bound: f64, what: &str) -> Result<(), ProgramError> {
        self.non_negative(field, x)?;
        self.within(field, x, bound, what)
    }

    fn position(&self, field: &Field<'_>, x: f64) -> Result<(), ProgramError> {
        self.within(field, x, MAX_POSITION_M, "workspace (metres)")
    }

    fn radius(&self, field: &Field<'_>, x: f64) -> Result<(), ProgramError> {
        self.up_to(field, x, MAX_RADIUS_M, "radius (metres)")
    }

    fn weight(&self, field: &Field<'_>, x: f64) -> Result<(), ProgramError> {
        self.up_to(field, x, MAX_WEIGHT, "weight")
    }

    fn magnitude(&self, field: &Field<'_>, x: f64) -> Result<(), ProgramError> {
        self.within(field, x, MAX_MAGNITUDE, "magnitude")
    }

    /// A position: each coordinate within the workspace box.
    fn point(&self, field: &Field<'_>, p: &Vec3) -> Result<(), ProgramError> {
        for (axis, x) in [("x", p.x), ("y", p.y), ("z", p.z)] {
            self.position(&field.child(axis), x)?;
        }
        Ok(())
    }

    /// A vector that is not a position (a gradient): each entry finite and within the magnitude.
    fn vector(&self, field: &Field<'_>, p: &Vec3) -> Result<(), ProgramError> {
        for (axis, x) in [("x", p.x), ("y", p.y), ("z", p.z)] {
            self.magnitude(&field.child(axis), x)?;
        }
        Ok(())
    }

    /// A whole value of `bytes` on the host, within [`Limits::max_value_bytes`].
    pub(crate) fn total(&self, field: &str, bytes: usize) -> Result<(), ProgramError> {
        if bytes > self.limits.max_value_bytes {
            return Err(self.fail(
                &Field::Name(field),
                format!(
                    "{bytes} bytes in all, more than the cap of {}",
                    self.limits.max_value_bytes
                ),
            ));
        }
        Ok(())
    }

    fn unique<'n>(
        &self,
        field: &Field<'_>,
        names: impl Iterator<Item = &'n str> + Clone,
    ) -> Result<(), ProgramError> {
        // Memories hold a few dozen names: comparing pairs beats building a set there; a long
        // list (up to the list cap) gets a set, so a hostile one costs n log n, not n^2.
        let small = names.clone().nth(SMALL_UNIQUE).is_none();
        let mut seen = std::collections::BTreeSet::new();
        for (i, name) in names.clone().enumerate() {
            let at = field.index(i);
            self.text_at(&at.child("name"), name)?;
            let duplicate = if small {
                names.clone().take(i).any(|earlier| earlier == name)
            } else {
                !seen.insert(name)
            };
            if duplicate {
                return Err(self.fail(&at.child("name"), format!("duplicate name {name:?}")));
            }
        }
        Ok(())
    }

    fn target(
        &self,
        field: &Field<'_>,
        t: &Target,
        keypoints: Option<&[Keypoint]>,
    ) -> Result<(), ProgramError> {
        match t {
            Target::Point(p) => self.point(field, p),
            Target::Keypoint(name) => {
                self.text_at(field, name)?;
                match keypoints {
                    Some(kps) if !kps.iter().any(|k| &k.name == name) => {
                        let mut known: Vec<&str> = kps.iter().map(|k| k.name.as_str()).collect();
                        known.sort_unstable();
                        Err(self.fail(
                            field,
                            format!("unknown keypoint {name:?} (known: {})", known.join(", ")),
                        ))
                    }
                    _ => Ok(()),
                }
            }
        }
    }

    /// A constraint. With `keypoints`, every keypoint target must be one of them.
    pub(crate) fn constraint(
        &self,
        c: &Constraint,
        field: &str,
        keypoints: Option<&[Keypoint]>,
    ) -> Result<(), ProgramError> {
        self.constraint_at(&Field::Name(field), c, keypoints)?;
        self.total(field, c.footprint())
    }

    fn constraint_at(
        &self,
        field: &Field<'_>,
        c: &Constraint,
        keypoints: Option<&[Keypoint]>,
    ) -> Result<(), ProgramError> {
        let terms = field.child("terms");
        self.len(&terms, c.terms.len())?;
        for (i, term) in c.terms.iter().enumerate() {
            let f = terms.index(i);
            self.weight(&f.child("weight"), term.weight)?;
            if let Steps::Range(r) = term.steps
                && r.start >= r.end
            {
                return Err(self.fail(
                    &f.child("steps"),
                    format!("empty range {}..{}", r.start, r.end),
                ));
            }
            let k = f.child("kind");
            match &term.kind {
                TermKind::Reach(t) => self.target(&k, t, keypoints)?,
                TermKind::ViaPoint(v) => {
                    self.target(&k.child("target"), &v.target, keypoints)?;
                    self.radius(&k.child("radius-m"), v.radius_m)?;
                }
                TermKind::KeepAbove(h) => self.position(&k, *h)?,
                TermKind::Avoid(s) => {
                    self.target(&k.child("center"), &s.center, keypoints)?;
                    self.radius(&k.child("radius-m"), s.radius_m)?;
                }
                TermKind::Gripper(_) => {}
            }
        }
        if let Some(custom) = &c.custom {
            let f = field.child("custom");
            self.text_at(&f.child("key"), &custom.key)?;
            let params = f.child("params");
            self.len(&params, custom.params.len())?;
            for (i, p) in custom.params.iter().enumerate() {
                self.magnitude(&params.index(i), *p)?;
            }
            self.weight(&f.child("weight"), custom.weight)?;
        }
        Ok(())
    }

    /// A memory record.
    pub(crate) fn memory(&self, m: &Memory) -> Result<(), ProgramError> {
        self.plan(&m.plan)?;
        self.active(m.active, m.plan.len())?;
        self.bindings(&m.bindings)?;
        self.counters(&m.counters)?;
        self.latches(&m.latches)?;
        self.total("memory", m.footprint())
    }

    /// A judgment: its reason within the string cap (and so the value within its total).
    pub(crate) fn judgment(&self, j: &crate::types::Judgment) -> Result<(), ProgramError> {
        self.text("judgment.reason", &j.reason)?;
        self.total("judgment", j.footprint())
    }

    /// rho_t of a plan of `plan_len` stages: at most the length (the length means "done").
    pub(crate) fn active(&self, active: u32, plan_len: usize) -> Result<(), ProgramError> {
        if active as usize > plan_len {
            return Err(self.fail(
                &Field::Name("memory.active"),
                format!("stage {active} of a {plan_len}-stage plan"),
            ));
        }
        Ok(())
    }

    /// The plan: its stages' texts, constraints, rules and votes.
    pub(crate) fn plan(&self, plan: &[Stage]) -> Result<(), ProgramError> {
        let field = Field::Name("memory.plan");
        self.len(&field, plan.len())?;
        for (i, stage) in plan.iter().enumerate() {
            let f = field.index(i);
            self.text_at(&f.child("name"), &stage.name)?;
            self.text_at(&f.child("instruction"), &stage.instruction)?;
            self.constraint_at(&f.child("constraint"), &stage.constraint, None)?;
            let v = &stage.verify;
            let verify = f.child("verify");
            if let Some(q) = &v.question {
                self.text_at(&verify.child("question"), q)?;
            }
            let rule = verify.child("rule");
            self.len(&rule, v.rule.len())?;
            for (j, check) in v.rule.iter().enumerate() {
                let c = rule.index(j);
                match check {
                    ProprioCheck::GripperBelow(x) | ProprioCheck::GripperAbove(x) => {
                        self.magnitude(&c, *x)?
                    }
                    ProprioCheck::EeBelow(x) | ProprioCheck::EeAbove(x) => self.position(&c, *x)?,
                    ProprioCheck::EeNear(via) => {
                        self.target(&c.child("target"), &via.target, None)?;
                        self.radius(&c.child("radius-m"), via.radius_m)?;
                    }
                }
            }
            if v.w == 0 || v.w > MAX_VOTE_WINDOW || v.k == 0 || v.k > v.w {
                return Err(self.fail(
                    &verify,
                    format!(
                        "vote {} of {} needs 1 <= k <= w <= {MAX_VOTE_WINDOW}",
                        v.k, v.w
                    ),
                ));
            }
        }
        Ok(())
    }

    /// B_t: unique names, finite numbers, texts within the cap.
    pub(crate) fn bindings(&self, bindings: &[Binding]) -> Result<(), ProgramError> {
        let field = Field::Name("memory.bindings");
        self.len(&field, bindings.len())?;
        self.unique(&field, bindings.iter().map(|b| b.name.as_str()))?;
        for (i, b) in bindings.iter().enumerate() {
            let at = field.index(i);
            let f = at.child("value");
            match &b.value {
                Value::Text(t) => self.text_at(&f, t)?,
                Value::Number(x) => self.finite(&f, *x)?,
                // A binding is the program's own data: finite is enough.
                Value::Point(p) => {
                    for (axis, x) in [("x", p.x), ("y", p.y), ("z", p.z)] {
                        self.finite(&f.child(axis), x)?;
                    }
                }
            }
        }
        Ok(())
    }

    /// N_t: unique names.
    pub(crate) fn counters(&self, counters: &[Counter]) -> Result<(), ProgramError> {
        let field = Field::Name("memory.counters");
        self.len(&field, counters.len())?;
        self.unique(&field, counters.iter().map(|c| c.name.as_str()))
    }

    /// F_t: unique names.
    pub(crate) fn latches(&self, latches: &[Latch]) -> Result<(), ProgramError> {
        let field = Field::Name("memory.latches");
        self.len(&field, latches.len())?;
        self.unique(&field, latches.iter().map(|l| l.name.as_str()))
    }

    /// A program reward over a trajectory of `steps` entries.
    pub(crate) fn reward(&self, r: &RewardValue, steps: usize) -> Result<(), ProgramError> {
        self.magnitude(&Field::Name("reward.value"), r.value)?;
        for (field, len) in [
            ("reward.grad-ee", r.grad_ee.len()),
            ("reward.grad-gripper", r.grad_gripper.len()),
        ] {
            if len != steps {
                return Err(self.fail(
                    &Field::Name(field),
                    format!("{len} entries for a {steps}-step trajectory"),
                ));
            }
        }
        let ee = Field::Name("reward.grad-ee");
        for (i, g) in r.grad_ee.iter().enumerate() {
            self.vector(&ee.index(i), g)?;
        }
        let gripper = Field::Name("reward.grad-gripper");
        for (i, g) in r.grad_gripper.iter().enumerate() {
            self.magnitude(&gripper.index(i), *g)?;
        }
        self.total("reward", r.footprint())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{
        Counter, Keypoint, ProgramReward, Stage, StepRange, Term, Verification, Via,
    };

    fn limits() -> Limits {
        Limits {
            max_list_len: 8,
            max_string_len: 16,
            ..Limits::default()
        }
    }

    fn stage(k: u32, w: u32) -> Stage {
        Stage {
            name: "s".into(),
            instruction: "do".into(),
            constraint: Constraint {
                terms: vec![],
                custom: None,
            },
            verify: Verification {
                question: None,
                rule: vec![],
                k,
                w,
            },
        }
    }

    fn memory() -> Memory {
        Memory {
            plan: vec![stage(3, 5)],
            active: 0,
            bindings: vec![],
            counters: vec![],
            latches: vec![],
        }
    }

    fn field_of(e: ProgramError) -> (String, String) {
        match e {
            ProgramError::InvalidOutput { field, reason, .. } => (field, reason),
            other => panic!("expected invalid output, got {other:?}"),
        }
    }

    fn memory_error(m: &Memory) -> (String, String) {
        field_of(Check::new("update", &limits()).memory(m).unwrap_err())
    }

    #[test]
    fn sound_memory_passes() {
        Check::new("init", &limits()).memory(&memory()).unwrap();
        let done = Memory {
            active: 1,
            ..memory()
        };
        Check::new("init", &limits()).memory(&done).unwrap();
    }

    #[test]
    fn active_stage_out_of_range_is_refused() {
        let (field, reason) = memory_error(&Memory {
            active: 2,
            ..memory()
        });
        assert_eq!(
            (field.as_str(), reason.as_str()),
            ("memory.active", "stage 2 of a 1-stage plan")
        );
    }

    #[test]
    fn impossible_votes_are_refused() {
        for (k, w) in [(0, 5), (6, 5), (1, 0), (3, MAX_VOTE_WINDOW + 1)] {
            let m = Memory {
                plan: vec![stage(k, w)],
                ..memory()
            };
            let (field, _) = memory_error(&m);
            assert_eq!(field, "memory.plan[0].verify", "k {k} w {w}");
        }
    }

    #[test]
    fn duplicate_names_and_oversized_lists_are_refused() {
        let c = |name: &str| Counter {
            name: name.into(),
            value: 1,
        };
        let m = Memory {
            counters: vec![c("a"), c("b"), c("a")],
            ..memory()
        };
        assert_eq!(
            memory_error(&m),
            (
                "memory.counters[2].name".into(),
                "duplicate name \"a\"".into()
            )
        );
        let m = Memory {
            counters: (0..9).map(|i| c(&i.to_string())).collect(),
            ..memory()
        };
        assert_eq!(
            memory_error(&m),
            (
                "memory.counters".into(),
                "9 entries, more than the cap of 8".into()
            )
        );
        let m = Memory {
            counters: vec![c("a name far longer than sixteen bytes")],
            ..memory()
        };
        assert_eq!(memory_error(&m).0, "memory.counters[0].name");
    }

    fn keypoints() -> Vec<Keypoint> {
        ["plate 2", "butter"]
            .iter()
            .map(|n| Keypoint {
                name: (*n).into(),
                position: Vec3 {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                },
                visible: true,
                confidence: 1.0,
            })
            .collect()
    }

    fn term(kind: TermKind, weight: f64, steps: Steps) -> Constraint {
        Constraint {
            terms: vec![Term {
                kind,
                weight,
                steps,
            }],
            custom: None,
        }
    }

    fn constraint_error(c: &Constraint) -> (String, String) {
        field_of(
            Check::new("select", &limits())
                .constraint(c, "constraint", Some(&keypoints()))
                .unwrap_err(),
        )
    }

    #[test]
    fn unknown_keypoint_is_refused_listing_the_known_ones() {
        let c = term(
            TermKind::Reach(Target::Keypoint("plate 3".into())),
            1.0,
            Steps::Last,
        );
        assert_eq!(
            constraint_error(&c),
            (
                "constraint.terms[0].kind".into(),
                "unknown keypoint \"plate 3\" (known: butter, plate 2)".into()
            )
        );
        let ok = term(
            TermKind::Reach(Target::Keypoint("plate 2".into())),
            1.0,
            Steps::Last,
        );
        Check::new("select", &limits())
            .constraint(&ok, "constraint", Some(&keypoints()))
            .unwrap();
    }

    #[test]
    fn bad_weights_radii_and_ranges_are_refused() {
        let reach = TermKind::Reach(Target::Point(Vec3 {
            x: 0.1,
            y: 0.0,
            z: 0.1,
        }));
        let c = term(reach.clone(), -1.0, Steps::All);
        assert_eq!(
            constraint_error(&c),
            ("constraint.terms[0].weight".into(), "-1 is negative".into())
        );
        let c = term(reach, 1.0, Steps::Range(StepRange { start: 4, end: 4 }));
        assert_eq!(
            constraint_error(&c),
            (
                "constraint.terms[0].steps".into(),
                "empty range 4..4".into()
            )
        );
        let via = TermKind::ViaPoint(Via {
            target: Target::Keypoint("butter".into()),
            radius_m: f64::NAN,
        });
        assert_eq!(
            constraint_error(&term(via, 1.0, Steps::All)).0,
            "constraint.terms[0].kind.radius-m"
        );
        let c = Constraint {
            terms: vec![],
            custom: Some(ProgramReward {
                key: "k".into(),
                params: vec![1.0, f64::NEG_INFINITY],
                weight: 1.0,
            }),
        };
        assert_eq!(constraint_error(&c).0, "constraint.custom.params[1]");
    }

    #[test]
    fn reward_gradients_must_match_the_trajectory() {
        let zero = Vec3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        };
        let r = RewardValue {
            value: 1.0,
            grad_ee: vec![zero; 3],
            grad_gripper: vec![0.0; 3],
        };
        Check::new("reward", &limits()).reward(&r, 3).unwrap();
        let e = field_of(Check::new("reward", &limits()).reward(&r, 4).unwrap_err());
        assert_eq!(
            e,
            (
                "reward.grad-ee".into(),
                "3 entries for a 4-step trajectory".into()
            )
        );
        let r = RewardValue {
            value: f64::NAN,
            ..r
        };
        assert_eq!(
            field_of(Check::new("reward", &limits()).reward(&r, 3).unwrap_err()).0,
            "reward.value"
        );
    }

    #[test]
    fn huge_finite_numbers_are_refused_naming_the_bound() {
        let far = TermKind::Reach(Target::Point(Vec3 {
            x: 0.1,
            y: 0.0,
            z: 1e30,
        }));
        assert_eq!(
            constraint_error(&term(far, 1.0, Steps::All)),
            (
                "constraint.terms[0].kind.z".into(),
                "1e30 is beyond the workspace (metres) bound of 1e1".into()
            )
        );
        let near = TermKind::Reach(Target::Point(Vec3 {
            x: 0.1,
            y: 0.0,
            z: 0.1,
        }));
        assert_eq!(
            constraint_error(&term(near.clone(), 1e308, Steps::All)),
            (
                "constraint.terms[0].weight".into(),
                "1e308 is beyond the weight bound of 1e6".into()
            )
        );
        let wide = TermKind::Avoid(crate::types::Sphere {
            center: Target::Keypoint("butter".into()),
            radius_m: 1e12,
        });
        assert_eq!(
            constraint_error(&term(wide, 1.0, Steps::All)).0,
            "constraint.terms[0].kind.radius-m"
        );
        assert_eq!(
            constraint_error(&term(TermKind::KeepAbove(-1e20), 1.0, Steps::All)).0,
            "constraint.terms[0].kind"
        );
        // Within the bounds: a target a metre off, a heavy weight.
        Check::new("select", &limits())
            .constraint(&term(near, MAX_WEIGHT, Steps::All), "constraint", None)
            .unwrap();
        let r = RewardValue {
            value: 1e300,
            grad_ee: vec![],
            grad_gripper: vec![],
        };
        let e = field_of(Check::new("reward", &limits()).reward(&r, 0).unwrap_err());
        assert_eq!(e.0, "reward.value");
    }

    #[test]
    fn a_memory_within_every_per_list_cap_is_refused_past_its_total() {
        let limits = Limits {
            max_value_bytes: 64 << 10,
            ..Limits::default()
        };
        // 40 stages of two 4096-byte strings: every list and string within its cap, 320 KiB in all.
        let text = "x".repeat(4096);
        let big = Stage {
            name: text.clone(),
            instruction: text,
            ..stage(1, 1)
        };
        let m = Memory {
            plan: vec![big; 40],
            ..memory()
        };
        let (field, reason) = field_of(Check::new("update", &limits).memory(&m).unwrap_err());
        assert_eq!(field, "memory");
        assert!(
            reason.ends_with("bytes in all, more than the cap of 65536"),
            "{reason}"
        );
        Check::new("update", &limits).memory(&memory()).unwrap();
    }
}
