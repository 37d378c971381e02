//! Checks on everything a program returns: sizes within the caps, numbers finite, indices in
//! range, keypoint targets grounded. A failed check names the field path and the reason.

use std::collections::BTreeSet;

use crate::bindings::v0_1_0::hymes::program::types::{
    Constraint, Keypoint, Memory, ProprioCheck, RewardValue, Steps, Target, TermKind, Value, Vec3,
};
use crate::{Limits, ProgramError};

/// Largest vote window a stage may ask for.
pub const MAX_VOTE_WINDOW: u32 = 64;

/// Validates the output of one call.
pub(crate) struct Check<'a> {
    function: &'static str,
    limits: &'a Limits,
}

impl<'a> Check<'a> {
    pub(crate) fn new(function: &'static str, limits: &'a Limits) -> Self {
        Check { function, limits }
    }

    fn fail(&self, field: impl Into<String>, reason: impl Into<String>) -> ProgramError {
        ProgramError::InvalidOutput {
            function: self.function,
            field: field.into(),
            reason: reason.into(),
        }
    }

    fn len(&self, field: &str, len: usize) -> Result<(), ProgramError> {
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

    pub(crate) fn text(&self, field: &str, text: &str) -> Result<(), ProgramError> {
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

    fn finite(&self, field: &str, x: f64) -> Result<(), ProgramError> {
        if !x.is_finite() {
            return Err(self.fail(field, format!("{x} is not a finite number")));
        }
        Ok(())
    }

    fn non_negative(&self, field: &str, x: f64) -> Result<(), ProgramError> {
        self.finite(field, x)?;
        if x < 0.0 {
            return Err(self.fail(field, format!("{x} is negative")));
        }
        Ok(())
    }

    fn point(&self, field: &str, p: &Vec3) -> Result<(), ProgramError> {
        for (axis, x) in [("x", p.x), ("y", p.y), ("z", p.z)] {
            self.finite(&format!("{field}.{axis}"), x)?;
        }
        Ok(())
    }

    fn unique<'n>(
        &self,
        field: &str,
        names: impl Iterator<Item = &'n str>,
    ) -> Result<(), ProgramError> {
        let mut seen = BTreeSet::new();
        for (i, name) in names.enumerate() {
            self.text(&format!("{field}[{i}].name"), name)?;
            if !seen.insert(name) {
                return Err(self.fail(
                    format!("{field}[{i}].name"),
                    format!("duplicate name {name:?}"),
                ));
            }
        }
        Ok(())
    }

    fn target(
        &self,
        field: &str,
        t: &Target,
        keypoints: Option<&[Keypoint]>,
    ) -> Result<(), ProgramError> {
        match t {
            Target::Point(p) => self.point(field, p),
            Target::Keypoint(name) => {
                self.text(field, name)?;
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
        self.len(&format!("{field}.terms"), c.terms.len())?;
        for (i, term) in c.terms.iter().enumerate() {
            let f = format!("{field}.terms[{i}]");
            self.non_negative(&format!("{f}.weight"), term.weight)?;
            if let Steps::Range(r) = term.steps
                && r.start >= r.end
            {
                return Err(self.fail(
                    format!("{f}.steps"),
                    format!("empty range {}..{}", r.start, r.end),
                ));
            }
            let k = format!("{f}.kind");
            match &term.kind {
                TermKind::Reach(t) => self.target(&k, t, keypoints)?,
                TermKind::ViaPoint(v) => {
                    self.target(&format!("{k}.target"), &v.target, keypoints)?;
                    self.non_negative(&format!("{k}.radius-m"), v.radius_m)?;
                }
                TermKind::KeepAbove(h) => self.finite(&k, *h)?,
                TermKind::Avoid(s) => {
                    self.target(&format!("{k}.center"), &s.center, keypoints)?;
                    self.non_negative(&format!("{k}.radius-m"), s.radius_m)?;
                }
                TermKind::Gripper(_) => {}
            }
        }
        if let Some(custom) = &c.custom {
            self.text(&format!("{field}.custom.key"), &custom.key)?;
            self.len(&format!("{field}.custom.params"), custom.params.len())?;
            for (i, p) in custom.params.iter().enumerate() {
                self.finite(&format!("{field}.custom.params[{i}]"), *p)?;
            }
            self.non_negative(&format!("{field}.custom.weight"), custom.weight)?;
        }
        Ok(())
    }

    /// A memory record.
    pub(crate) fn memory(&self, m: &Memory) -> Result<(), ProgramError> {
        self.len("memory.plan", m.plan.len())?;
        self.len("memory.bindings", m.bindings.len())?;
        self.len("memory.counters", m.counters.len())?;
        self.len("memory.latches", m.latches.len())?;
        if m.active as usize > m.plan.len() {
            return Err(self.fail(
                "memory.active",
                format!("stage {} of a {}-stage plan", m.active, m.plan.len()),
            ));
        }
        for (i, stage) in m.plan.iter().enumerate() {
            let f = format!("memory.plan[{i}]");
            self.text(&format!("{f}.name"), &stage.name)?;
            self.text(&format!("{f}.instruction"), &stage.instruction)?;
            self.constraint(&stage.constraint, &format!("{f}.constraint"), None)?;
            let v = &stage.verify;
            if let Some(q) = &v.question {
                self.text(&format!("{f}.verify.question"), q)?;
            }
            self.len(&format!("{f}.verify.rule"), v.rule.len())?;
            for (j, check) in v.rule.iter().enumerate() {
                let c = format!("{f}.verify.rule[{j}]");
                match check {
                    ProprioCheck::GripperBelow(x)
                    | ProprioCheck::GripperAbove(x)
                    | ProprioCheck::EeBelow(x)
                    | ProprioCheck::EeAbove(x) => self.finite(&c, *x)?,
                    ProprioCheck::EeNear(via) => {
                        self.target(&format!("{c}.target"), &via.target, None)?;
                        self.non_negative(&format!("{c}.radius-m"), via.radius_m)?;
                    }
                }
            }
            if v.w == 0 || v.w > MAX_VOTE_WINDOW || v.k == 0 || v.k > v.w {
                return Err(self.fail(
                    format!("{f}.verify"),
                    format!(
                        "vote {} of {} needs 1 <= k <= w <= {MAX_VOTE_WINDOW}",
                        v.k, v.w
                    ),
                ));
            }
        }
        self.unique(
            "memory.bindings",
            m.bindings.iter().map(|b| b.name.as_str()),
        )?;
        self.unique(
            "memory.counters",
            m.counters.iter().map(|c| c.name.as_str()),
        )?;
        self.unique("memory.latches", m.latches.iter().map(|l| l.name.as_str()))?;
        for (i, b) in m.bindings.iter().enumerate() {
            let f = format!("memory.bindings[{i}].value");
            match &b.value {
                Value::Text(t) => self.text(&f, t)?,
                Value::Number(x) => self.finite(&f, *x)?,
                Value::Point(p) => self.point(&f, p)?,
            }
        }
        Ok(())
    }

    /// A program reward over a trajectory of `steps` entries.
    pub(crate) fn reward(&self, r: &RewardValue, steps: usize) -> Result<(), ProgramError> {
        self.finite("reward.value", r.value)?;
        for (field, len) in [
            ("reward.grad-ee", r.grad_ee.len()),
            ("reward.grad-gripper", r.grad_gripper.len()),
        ] {
            if len != steps {
                return Err(self.fail(
                    field,
                    format!("{len} entries for a {steps}-step trajectory"),
                ));
            }
        }
        for (i, g) in r.grad_ee.iter().enumerate() {
            self.point(&format!("reward.grad-ee[{i}]"), g)?;
        }
        for (i, g) in r.grad_gripper.iter().enumerate() {
            self.finite(&format!("reward.grad-gripper[{i}]"), *g)?;
        }
        Ok(())
    }
}
