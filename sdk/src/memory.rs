//! Memory accessors by name: the plan cursor rho_t, bindings B_t, counters N_t, latches F_t.
//!
//! Missing names read as "nothing yet": counter 0, latch false, binding `None`. Writers insert or
//! overwrite, keeping each list in insertion order so traces read naturally.
//!
//! Two patterns on top of them:
//! - last-seen positions: [`Memory::remember_position`] binds `seen <name>` to where perception put
//!   a keypoint (at `init`, before it is hidden or moved), [`Memory::refresh_seen`] keeps the binding
//!   current while the point is visible, and [`Memory::locate`] answers "where is it now, as far as
//!   we know";
//! - re-arming latches: [`Memory::armed`], [`Memory::disarm`], [`Memory::rearm_when`]: an event
//!   counts once, then not again until a condition re-arms it (a press until the finger lifts, a
//!   pour until the bottle is turned back).

use crate::{Binding, Counter, Latch, Memory, Observation, Stage, Value, Vec3};

/// Prefix of the bindings [`Memory::remember_position`] writes: `seen butter`.
pub const SEEN_PREFIX: &str = "seen ";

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

    /// Go back to the previous stage (no further than the first): a stage whose result was undone,
    /// such as an object dropped before it reached its container, must be done again.
    pub fn retreat(&mut self) {
        self.active = self.active.saturating_sub(1).min(self.plan.len() as u32);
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
        self.written.counters |= set_entry(&mut self.counters, name, value);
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
        self.written.latches |= set_entry(&mut self.latches, name, value);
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
        self.written.bindings |= set_entry(&mut self.bindings, name, value);
    }
}

/// A named entry of B_t, N_t or F_t.
trait Entry {
    type Value: PartialEq;
    fn new(name: &str, value: Self::Value) -> Self;
    fn name(&self) -> &str;
    fn value_mut(&mut self) -> &mut Self::Value;
}

macro_rules! entry {
    ($($entry:ident: $value:ty),*) => {$(
        impl Entry for $entry {
            type Value = $value;
            fn new(name: &str, value: $value) -> Self {
                $entry {
                    name: name.into(),
                    value,
                }
            }
            fn name(&self) -> &str {
                &self.name
            }
            fn value_mut(&mut self) -> &mut $value {
                &mut self.value
            }
        }
    )*};
}

entry!(Binding: Value, Counter: i64, Latch: bool);

/// Set `name` to `value` in `entries` (appended when new, so lists keep insertion order) and say
/// whether that changed anything: only a change is written back to the host.
fn set_entry<E: Entry>(entries: &mut Vec<E>, name: &str, value: E::Value) -> bool {
    match entries.iter_mut().find(|e| e.name() == name) {
        Some(e) => {
            let slot = e.value_mut();
            let changed = *slot != value;
            *slot = value;
            changed
        }
        None => {
            entries.push(E::new(name, value));
            true
        }
    }
}

impl Memory {
    /// The active stage's name, or `None` once the plan is complete.
    pub fn stage_name(&self) -> Option<&str> {
        self.stage().map(|s| s.name.as_str())
    }

    /// Bind `name` to a point.
    pub fn bind_point(&mut self, name: &str, point: Vec3) {
        self.bind(name, Value::Point(point));
    }

    /// Bind `name` to text.
    pub fn bind_text(&mut self, name: &str, text: &str) {
        self.bind(name, Value::Text(text.into()));
    }

    /// Bind `name` to a number.
    pub fn bind_number(&mut self, name: &str, number: f64) {
        self.bind(name, Value::Number(number));
    }

    /// Bind `seen <name>` to where `observation` puts keypoint `name` (its position when visible,
    /// else the last known one perception reports) and return it; `None`, binding nothing, when
    /// there is no such keypoint. Call it at `init` for everything that will be hidden or moved.
    pub fn remember_position(&mut self, observation: &Observation, name: &str) -> Option<Vec3> {
        let point = observation.position(name)?;
        self.bind_point(&format!("{SEEN_PREFIX}{name}"), point);
        Some(point)
    }

    /// Re-bind `seen <name>` after the object was let go somewhere unplanned: where `observation`
    /// puts it now, but no higher than it was remembered (an object that fell out of sight keeps
    /// the position it was last seen at, in the air above where it landed). Returns the point.
    pub fn remember_landing(&mut self, observation: &Observation, name: &str) -> Option<Vec3> {
        let now = observation.position(name)?;
        let z = self.seen(name).map_or(now.z, |before| before.z.min(now.z));
        let point = Vec3 { z, ..now };
        self.bind_point(&format!("{SEEN_PREFIX}{name}"), point);
        Some(point)
    }

    /// Re-bind `seen <name>` for each of `names` that `observation` shows as visible; hidden
    /// ones keep the position they were last seen at.
    pub fn refresh_seen<'a>(
        &mut self,
        observation: &Observation,
        names: impl IntoIterator<Item = &'a str>,
    ) {
        for name in names {
            if observation.sees(name) {
                self.remember_position(observation, name);
            }
        }
    }

    /// The position bound by [`Memory::remember_position`] for `name`.
    pub fn seen(&self, name: &str) -> Option<Vec3> {
        self.point(&format!("{SEEN_PREFIX}{name}"))
    }

    /// Where to pick `name` up: its remembered resting place (`seen <name>`, averaged over the
    /// sightings while it lay still) when there is one, else [`Memory::locate`].
    pub fn resting_or_located(&self, observation: &Observation, name: &str) -> Option<Vec3> {
        self.seen(name).or_else(|| self.locate(observation, name))
    }

    /// Where `name` is, as far as this memory knows: its position now when `observation` sees it,
    /// else the remembered `seen <name>`, else the last known position perception reports.
    pub fn locate(&self, observation: &Observation, name: &str) -> Option<Vec3> {
        match observation.keypoint(name) {
            Some(k) if k.visible => Some(k.position),
            k => self.seen(name).or(k.map(|k| k.position)),
        }
    }

    /// Whether the re-arming latch `name` is armed; an unset latch is armed.
    pub fn armed(&self, name: &str) -> bool {
        self.latches
            .iter()
            .find(|l| l.name == name)
            .is_none_or(|l| l.value)
    }

    /// Disarm latch `name`: [`Memory::armed`] is false until it is re-armed.
    pub fn disarm(&mut self, name: &str) {
        self.set_latch(name, false);
    }

    /// Re-arm latch `name`.
    pub fn rearm(&mut self, name: &str) {
        self.set_latch(name, true);
    }

    /// Re-arm latch `name` when `condition` holds (a disarmed latch stays so otherwise).
    pub fn rearm_when(&mut self, name: &str, condition: bool) {
        if condition {
            self.rearm(name);
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::{Keypoint, Memory, Observation, Proprio, Value, stage, vec3};

    fn observation(butter_visible: bool, x: f64) -> Observation {
        Observation {
            step: 0,
            time_s: 0.0,
            proprio: Proprio {
                joints_rad: vec![0.0; 5],
                ee_position: vec3(0.2, 0.0, 0.14),
                gripper: 1.0,
            },
            keypoints: vec![Keypoint {
                name: "butter".into(),
                position: vec3(x, 0.1, 0.02),
                visible: butter_visible,
                confidence: 1.0,
            }],
            cue: None,
        }
    }

    #[test]
    fn a_pick_goes_to_the_resting_place_before_the_position_now() {
        let mut m = Memory::new([stage("a", "a")]);
        // Nothing remembered: where perception sees it now.
        assert_eq!(
            m.resting_or_located(&observation(true, 0.3), "butter"),
            Some(vec3(0.3, 0.1, 0.02))
        );
        m.bind_point("seen butter", vec3(0.2, 0.1, 0.02));
        // Remembered: the resting place, even while a sighting puts it elsewhere.
        assert_eq!(
            m.resting_or_located(&observation(true, 0.3), "butter"),
            Some(vec3(0.2, 0.1, 0.02))
        );
        assert_eq!(
            m.resting_or_located(&observation(true, 0.3), "toaster"),
            None
        );
    }

    #[test]
    fn last_seen_positions_are_remembered_and_located() {
        let mut m = Memory::new([stage("a", "a")]);
        assert_eq!(
            m.remember_position(&observation(false, 0.2), "butter"),
            Some(vec3(0.2, 0.1, 0.02))
        );
        assert_eq!(
            m.remember_position(&observation(false, 0.2), "toaster"),
            None
        );
        assert_eq!(m.seen("butter"), Some(vec3(0.2, 0.1, 0.02)));
        assert_eq!(m.point("seen butter"), m.seen("butter"));
        // Hidden: the remembered position wins over what perception reports now.
        assert_eq!(
            m.locate(&observation(false, 0.3), "butter"),
            Some(vec3(0.2, 0.1, 0.02))
        );
        // Visible: where it is now; a refresh then remembers that.
        assert_eq!(
            m.locate(&observation(true, 0.3), "butter"),
            Some(vec3(0.3, 0.1, 0.02))
        );
        m.refresh_seen(&observation(false, 0.4), ["butter"]);
        assert_eq!(m.seen("butter"), Some(vec3(0.2, 0.1, 0.02)));
        m.refresh_seen(&observation(true, 0.4), ["butter"]);
        assert_eq!(m.seen("butter"), Some(vec3(0.4, 0.1, 0.02)));
        // A landing keeps the lower of the two heights.
        assert_eq!(
            m.remember_landing(&observation(false, 0.6), "butter"),
            Some(vec3(0.6, 0.1, 0.02))
        );
        // Never remembered: perception's last known position.
        let fresh = Memory::new([stage("a", "a")]);
        assert_eq!(
            fresh.locate(&observation(false, 0.5), "butter"),
            Some(vec3(0.5, 0.1, 0.02))
        );
        assert_eq!(fresh.locate(&observation(false, 0.5), "toaster"), None);
    }

    #[test]
    fn re_arming_latches_start_armed() {
        let mut m = Memory::new([stage("press 1", "press")]);
        assert_eq!(m.stage_name(), Some("press 1"));
        assert!(m.armed("press"));
        m.disarm("press");
        assert!(!m.armed("press"));
        m.rearm_when("press", false);
        assert!(!m.armed("press"));
        m.rearm_when("press", true);
        assert!(m.armed("press"));
        m.bind_text("cue", "2");
        m.bind_number("pours", 3.0);
        assert_eq!(m.text("cue"), Some("2"));
        assert_eq!(m.number("pours"), Some(3.0));
    }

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
        m.retreat();
        assert_eq!(m.stage_name(), Some("a"));
        m.retreat();
        assert_eq!(m.active, 0);
    }
}
