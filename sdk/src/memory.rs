//! Memory accessors by name: the plan cursor rho_t, bindings B_t, counters N_t, latches F_t.
//!
//! Missing names read as "nothing yet": counter 0, latch false, binding `None`. Writers insert or
//! overwrite, keeping each list in insertion order so traces read naturally.

use crate::{Binding, Counter, Latch, Memory, Stage, Value, Vec3};

impl Memory {
    /// The active stage, or `None` once the plan is complete.
    pub fn stage(&self) -> Option<&Stage> {
        self.plan.get(self.active as usize)
    }

    /// Whether every stage is complete.
    pub fn is_done(&self) -> bool {
        self.active as usize >= self.plan.len()
    }

    /// Move to the next stage (no further than "done").
    pub fn advance(&mut self) {
        if !self.is_done() {
            self.active += 1;
        }
    }

    /// Counter `name`, 0 when unset.
    pub fn counter(&self, name: &str) -> i64 {
        self.counters
            .iter()
            .find(|c| c.name == name)
            .map_or(0, |c| c.value)
    }

    /// Set counter `name`.
    pub fn set_counter(&mut self, name: &str, value: i64) {
        match self.counters.iter_mut().find(|c| c.name == name) {
            Some(c) => c.value = value,
            None => self.counters.push(Counter {
                name: name.into(),
                value,
            }),
        }
    }

    /// Add one to counter `name` and return the new value.
    pub fn increment(&mut self, name: &str) -> i64 {
        let value = self.counter(name).saturating_add(1);
        self.set_counter(name, value);
        value
    }

    /// Latch `name`, false when unset.
    pub fn latch(&self, name: &str) -> bool {
        self.latches
            .iter()
            .find(|l| l.name == name)
            .is_some_and(|l| l.value)
    }

    /// Set latch `name`.
    pub fn set_latch(&mut self, name: &str, value: bool) {
        match self.latches.iter_mut().find(|l| l.name == name) {
            Some(l) => l.value = value,
            None => self.latches.push(Latch {
                name: name.into(),
                value,
            }),
        }
    }

    /// Binding `name`, if bound.
    pub fn binding(&self, name: &str) -> Option<&Value> {
        self.bindings
            .iter()
            .find(|b| b.name == name)
            .map(|b| &b.value)
    }

    /// Binding `name` when it holds text.
    pub fn text(&self, name: &str) -> Option<&str> {
        match self.binding(name) {
            Some(Value::Text(t)) => Some(t),
            _ => None,
        }
    }

    /// Binding `name` when it holds a point.
    pub fn point(&self, name: &str) -> Option<Vec3> {
        match self.binding(name) {
            Some(Value::Point(p)) => Some(*p),
            _ => None,
        }
    }

    /// Binding `name` when it holds a number.
    pub fn number(&self, name: &str) -> Option<f64> {
        match self.binding(name) {
            Some(Value::Number(n)) => Some(*n),
            _ => None,
        }
    }

    /// Bind `name` to `value`.
    pub fn bind(&mut self, name: &str, value: Value) {
        match self.bindings.iter_mut().find(|b| b.name == name) {
            Some(b) => b.value = value,
            None => self.bindings.push(Binding {
                name: name.into(),
                value,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::{Memory, Value, stage, vec3};

    #[test]
    fn accessors_default_then_overwrite() {
        let mut m = Memory::new([stage("a", "a")]);
        assert_eq!(m.counter("pours"), 0);
        assert_eq!(m.increment("pours"), 1);
        assert_eq!(m.increment("pours"), 2);
        m.set_counter("pours", 7);
        assert_eq!(m.counter("pours"), 7);
        assert_eq!(m.counters.len(), 1);

        assert!(!m.latch("door open"));
        m.set_latch("door open", true);
        assert!(m.latch("door open"));

        assert_eq!(m.binding("slot"), None);
        m.bind("slot", Value::Text("drawer 2".into()));
        assert_eq!(m.text("slot"), Some("drawer 2"));
        m.bind("slot", Value::Point(vec3(0.1, 0.2, 0.0)));
        assert_eq!(m.text("slot"), None);
        assert_eq!(m.point("slot"), Some(vec3(0.1, 0.2, 0.0)));
        assert_eq!(m.bindings.len(), 1);
    }

    #[test]
    fn advance_stops_at_done() {
        let mut m = Memory::new([stage("a", "a")]);
        assert_eq!(m.stage().map(|s| s.name.as_str()), Some("a"));
        m.advance();
        assert!(m.is_done());
        assert!(m.stage().is_none());
        m.advance();
        assert_eq!(m.active, 1);
    }
}
