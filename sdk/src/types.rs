//! The values a program works with. Most are the interface's own types (re-exported at the crate
//! root); these four are the SDK's: the interface sends keypoint names once and memory only when
//! it changed (`hymes:program@0.3.0`'s `sync`), and the SDK puts them back together, so a
//! program reads whole observations and a whole memory.

use crate::{Binding, Chunk, Counter, Latch, Proprio, Stage, Vec3, VlmVerdict};

/// A keypoint's name: shared text that reads as a `str` (`&*name`, `name.as_str()`, `name ==
/// "cup"`). The host sends the names once; sharing them lets the SDK hand every call its keypoints
/// without copying a name (16 copies and frees were about 5,500 of a trivial call's 14,000 fuel).
#[derive(Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Name(std::sync::Arc<str>);

impl Name {
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::ops::Deref for Name {
    type Target = str;
    fn deref(&self) -> &str {
        &self.0
    }
}

impl AsRef<str> for Name {
    fn as_ref(&self) -> &str {
        &self.0
    }
}

impl std::borrow::Borrow<str> for Name {
    fn borrow(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Debug for Name {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Debug::fmt(&*self.0, f)
    }
}

impl std::fmt::Display for Name {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Display::fmt(&*self.0, f)
    }
}

impl From<&str> for Name {
    fn from(name: &str) -> Self {
        Name(name.into())
    }
}

impl From<String> for Name {
    fn from(name: String) -> Self {
        Name(name.into())
    }
}

impl From<Name> for String {
    fn from(name: Name) -> Self {
        name.0.to_string()
    }
}

impl PartialEq<str> for Name {
    fn eq(&self, other: &str) -> bool {
        *self.0 == *other
    }
}

impl PartialEq<&str> for Name {
    fn eq(&self, other: &&str) -> bool {
        *self.0 == **other
    }
}

impl PartialEq<String> for Name {
    fn eq(&self, other: &String) -> bool {
        *self.0 == **other
    }
}

impl PartialEq<Name> for str {
    fn eq(&self, other: &Name) -> bool {
        *self == *other.0
    }
}

impl PartialEq<Name> for &str {
    fn eq(&self, other: &Name) -> bool {
        **self == *other.0
    }
}

/// A named scene point as perception grounded it (a detector on a real robot, the simulator's
/// ground truth with optional noise in the arena).
#[derive(Debug, Clone, PartialEq)]
pub struct Keypoint {
    /// Symbolic name, e.g. "butter", "plate 2", "button 1". Unique within an observation.
    pub name: Name,
    /// Last grounded position. When `visible` is false, this is the last known position.
    pub position: Vec3,
    /// Whether perception sees the point in this frame (false when occluded or removed).
    pub visible: bool,
    /// Detector confidence in 0..1.
    pub confidence: f32,
}

/// What the program sees at a control step (o_t).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Control step index, from 0 at the episode start.
    pub step: u32,
    /// Time since the episode start, seconds.
    pub time_s: f64,
    pub proprio: Proprio,
    /// Grounded keypoints, in a stable order chosen by the host.
    pub keypoints: Vec<Keypoint>,
    /// Text that perception read from the scene (a cue card) in this frame, if any.
    pub cue: Option<String>,
}

/// What `verify` judges from: the verification window W_t.
#[derive(Debug, Clone, PartialEq)]
pub struct Evidence {
    /// Control step of this query.
    pub step: u32,
    /// Recent proprioception, oldest first; the last entry is the latest.
    pub proprio: Vec<Proprio>,
    /// The action chunks executed in the window, oldest first.
    pub chunks: Vec<Chunk>,
    /// Latest grounded keypoints.
    pub keypoints: Vec<Keypoint>,
    /// The VLM verdict for this query, when the VLM has answered one.
    pub vlm: Option<VlmVerdict>,
}

impl Evidence {
    /// How many control steps before this query the VLM's question was asked, when there is an
    /// answer: a VLM answers some steps after it is asked, about the frames it had then, so an old
    /// answer may describe the scene before the arm's last moves.
    pub fn vlm_age(&self) -> Option<u32> {
        self.vlm
            .as_ref()
            .map(|v| self.step.saturating_sub(v.asked_at))
    }
}

/// Which parts of a [`Memory`] an `update` wrote (the host gets only those back).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Written {
    pub(crate) plan: bool,
    pub(crate) bindings: bool,
    pub(crate) counters: bool,
    pub(crate) latches: bool,
}

/// The memory s_t = (plan, rho_t, B_t, N_t, F_t). The host owns it and records it at every step;
/// a program reads it and, in `update`, writes it through the accessors ([`Memory::counter`],
/// [`Memory::set_counter`], [`Memory::bind`], [`Memory::advance`], [`Memory::plan_mut`], ...).
#[derive(Debug, Clone, Default)]
pub struct Memory {
    pub(crate) plan: Vec<Stage>,
    pub(crate) active: u32,
    pub(crate) bindings: Vec<Binding>,
    pub(crate) counters: Vec<Counter>,
    pub(crate) latches: Vec<Latch>,
    pub(crate) written: Written,
}

/// Two memories are equal when their contents are (whatever each wrote).
impl PartialEq for Memory {
    fn eq(&self, other: &Self) -> bool {
        self.plan == other.plan
            && self.active == other.active
            && self.bindings == other.bindings
            && self.counters == other.counters
            && self.latches == other.latches
    }
}

impl Memory {
    /// The ordered stages.
    pub fn plan(&self) -> &[Stage] {
        &self.plan
    }

    /// The plan, to change it (insert a stage, drop one, rewrite a constraint).
    pub fn plan_mut(&mut self) -> &mut Vec<Stage> {
        self.written.plan = true;
        &mut self.plan
    }

    /// rho_t: the index of the active stage; the plan's length once the task is done.
    pub fn active(&self) -> u32 {
        self.active
    }

    /// Make stage `index` active (no further than "done", the plan's length).
    pub fn set_active(&mut self, index: u32) {
        self.active = index.min(self.plan.len() as u32);
    }

    /// B_t, in insertion order.
    pub fn bindings(&self) -> &[Binding] {
        &self.bindings
    }

    /// N_t, in insertion order.
    pub fn counters(&self) -> &[Counter] {
        &self.counters
    }

    /// F_t, in insertion order.
    pub fn latches(&self) -> &[Latch] {
        &self.latches
    }
}

#[cfg(test)]
mod tests {
    use super::Name;

    #[test]
    fn a_name_reads_and_compares_as_its_text() {
        let name = Name::from("plate 2");
        assert_eq!(name, "plate 2");
        assert_eq!("plate 2", name);
        assert_eq!(name, String::from("plate 2"));
        assert_ne!(name, "plate 1");
        assert!(name.starts_with("plate"));
        assert_eq!(name.as_str(), "plate 2");
        assert_eq!(format!("{name} / {name:?}"), "plate 2 / \"plate 2\"");
        assert_eq!(String::from(name.clone()), "plate 2");
        assert_eq!(name.clone(), Name::from(String::from("plate 2")));
    }
}
