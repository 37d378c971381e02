//! Stages and their ground-truth checks.
//!
//! A task's stages are ordered; the arena advances through them as each check first holds (the
//! RoboMemArena rule: a stage counts only once every earlier stage has). CSR is the share of stages
//! completed. TSR is the goal predicate alone at the episode's end (RoboMemArena's definition):
//! every goal check true now (objects where they belong and not held, counts exact, the arm back
//! at rest). A goal describes a finished task, so a memoryless policy cannot satisfy it by passing
//! through it. Where the finished state alone does not say the task was done (a sequence's order,
//! a block put back where it already stood), the goal also asks for the first
//! `goal_after_stages` ordered stages, which record that history.

use nalgebra::Vector3;
use serde::Serialize;

use crate::{
    catalog::{Item, Kind},
    world::{Support, World},
};

/// A ground-truth predicate on the world.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Check {
    /// The gripper holds the item.
    Holding(Item),
    /// The gripper holds the item with its grasp point above this height, metres.
    Lifted(Item, f64),
    /// The object rests inside the container.
    Inside(Item, Item),
    /// The object rests on the table within `radius_m` of a point.
    RestingNear {
        item: Item,
        xy_m: [f64; 2],
        radius_m: f64,
    },
    /// At least this many pours over the target.
    PoursAtLeast(Item, u32),
    /// Exactly this many pours over the target.
    PoursExactly(Item, u32),
    PressesAtLeast(u32),
    PressesExactly(u32),
    /// A handle opened to at least 80 % of its travel.
    Opened(Item),
    /// A handle shut to at most 10 % of its travel.
    Shut(Item),
    /// The object is still where it started and not held.
    Untouched(Item, [f64; 3]),
    /// The arm back at rest: the TCP within `within_m` of the home pose's TCP and not touching
    /// the button (over its top and less than the episode's re-arming lift above it).
    AtRest {
        within_m: f64,
    },
}

impl Check {
    pub(crate) fn holds(&self, w: &World) -> bool {
        match *self {
            Check::Holding(item) => w.held == Some(item),
            Check::Lifted(item, z) => w.held == Some(item) && w.pos[item.slot()].z > z,
            Check::Inside(item, c) => w.support[item.slot()] == Support::In(c),
            Check::RestingNear {
                item,
                xy_m,
                radius_m,
            } => {
                w.support[item.slot()] == Support::Table
                    && (w.pos[item.slot()].xy() - nalgebra::Vector2::from(xy_m)).norm() <= radius_m
            }
            Check::PoursAtLeast(t, n) => w.pours[t.slot()] >= n,
            Check::PoursExactly(t, n) => w.pours[t.slot()] == n,
            Check::PressesAtLeast(n) => w.presses >= n,
            Check::PressesExactly(n) => w.presses == n,
            Check::Opened(h) => rail_fraction(w, h) >= 0.8,
            Check::Shut(h) => rail_fraction(w, h) <= 0.1,
            Check::Untouched(item, p) => {
                w.held != Some(item) && (w.pos[item.slot()] - Vector3::from(p)).norm() < 1e-6
            }
            Check::AtRest { within_m } => {
                let home = hymes_so101::tcp_position(&hymes_so101::HOME_RAD);
                (w.tcp - home).norm() <= within_m && !touching_button(w)
            }
        }
    }

    /// Whether the check is about history (how many pours or presses so far) rather than a state
    /// of the scene a frame shows.
    pub fn is_history(&self) -> bool {
        matches!(
            self,
            Check::PoursAtLeast(..)
                | Check::PoursExactly(..)
                | Check::PressesAtLeast(_)
                | Check::PressesExactly(_)
        )
    }

    /// The item whose state the check is about (what a judge must see to tell): `None` for the
    /// arm's own pose.
    pub fn subject(&self) -> Option<Item> {
        match *self {
            Check::Holding(item)
            | Check::Lifted(item, _)
            | Check::Inside(item, _)
            | Check::RestingNear { item, .. }
            | Check::Untouched(item, _)
            | Check::PoursAtLeast(item, _)
            | Check::PoursExactly(item, _)
            | Check::Opened(item)
            | Check::Shut(item) => Some(item),
            Check::PressesAtLeast(_) | Check::PressesExactly(_) => Some(Item::Button),
            Check::AtRest { .. } => None,
        }
    }
}

fn touching_button(w: &World) -> bool {
    let b = Item::Button;
    let Kind::Button { radius_m, top_m } = w.kind(b) else {
        return false;
    };
    w.present[b.slot()]
        && (w.tcp.xy() - w.pos[b.slot()].xy()).norm() < radius_m
        && w.tcp.z < top_m + w.physics.rearm_lift_m
}

fn rail_fraction(w: &World, handle: Item) -> f64 {
    match w.kind(handle) {
        Kind::Handle { travel_m, .. } => w.rail_m[handle.slot()] / travel_m,
        _ => 0.0,
    }
}

/// One ordered stage: a short name (as the facts list them) and its check.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stage {
    pub name: String,
    pub check: Check,
}

impl Stage {
    pub(crate) fn new(name: impl Into<String>, check: Check) -> Self {
        Self {
            name: name.into(),
            check,
        }
    }
}

/// Stage bookkeeping of one episode.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Progress {
    pub stages: Vec<Stage>,
    pub goal: Vec<Check>,
    /// The goal holds only once this many ordered stages are complete (0 for most tasks).
    pub goal_after_stages: usize,
    /// Stages completed in order; `done_at[k]` is the step at which stage k completed.
    pub done_at: Vec<u32>,
}

impl Progress {
    pub fn new(stages: Vec<Stage>, goal: Vec<Check>, goal_after_stages: usize) -> Self {
        Self {
            goal_after_stages: goal_after_stages.min(stages.len()),
            stages,
            goal,
            done_at: Vec::new(),
        }
    }

    /// Advance through every stage whose check now holds (several may complete in one step).
    pub fn update(&mut self, w: &World, step: u32) {
        while let Some(stage) = self.stages.get(self.done_at.len()) {
            if !stage.check.holds(w) {
                break;
            }
            self.done_at.push(step);
        }
    }

    pub fn completed(&self) -> usize {
        self.done_at.len()
    }

    pub fn csr(&self) -> f64 {
        if self.stages.is_empty() {
            return 0.0;
        }
        self.completed() as f64 / self.stages.len() as f64
    }

    /// The goal predicate now: every goal check, after the required ordered stages.
    pub fn goal_reached(&self, w: &World) -> bool {
        self.completed() >= self.goal_after_stages && self.goal.iter().all(|c| c.holds(w))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sequence() -> Progress {
        let (b, p, basket) = (Item::Butter, Item::Popcorn, Item::Basket);
        Progress::new(
            vec![
                Stage::new("pick butter", Check::Holding(b)),
                Stage::new("place butter in basket", Check::Inside(b, basket)),
                Stage::new("pick popcorn", Check::Holding(p)),
                Stage::new("place popcorn in basket", Check::Inside(p, basket)),
            ],
            vec![Check::Inside(b, basket), Check::Inside(p, basket)],
            4,
        )
    }

    #[test]
    fn stages_count_only_in_order() {
        let mut w = World::new(0.0);
        let mut progress = sequence();
        // popcorn first: nothing counts, even once both are in the basket
        w.held = Some(Item::Popcorn);
        progress.update(&w, 1);
        w.held = None;
        w.support[Item::Popcorn.slot()] = Support::In(Item::Basket);
        w.support[Item::Butter.slot()] = Support::In(Item::Basket);
        progress.update(&w, 2);
        assert_eq!(progress.completed(), 0);
        assert!(!progress.goal_reached(&w));
        assert_eq!(progress.csr(), 0.0);
    }

    #[test]
    fn the_right_order_completes_and_reaches_the_goal() {
        let mut w = World::new(0.0);
        let mut progress = sequence();
        w.held = Some(Item::Butter);
        w.support[Item::Butter.slot()] = Support::Held;
        progress.update(&w, 1);
        w.held = None;
        w.support[Item::Butter.slot()] = Support::In(Item::Basket);
        progress.update(&w, 2);
        assert_eq!(progress.completed(), 2);
        assert_eq!(progress.csr(), 0.5);
        w.held = Some(Item::Popcorn);
        progress.update(&w, 3);
        w.held = None;
        w.support[Item::Popcorn.slot()] = Support::In(Item::Basket);
        progress.update(&w, 4);
        assert_eq!(progress.done_at, vec![1, 2, 3, 4]);
        assert!(progress.goal_reached(&w));
        // taking the butter out again undoes the goal but not the stages
        w.support[Item::Butter.slot()] = Support::Table;
        assert!(!progress.goal_reached(&w));
        assert_eq!(progress.csr(), 1.0);
    }

    #[test]
    fn without_required_stages_the_goal_is_the_final_state_alone() {
        let mut w = World::new(0.0);
        let mut progress = sequence();
        progress.goal_after_stages = 0;
        // popcorn first, then butter: no stage counts, yet both end in the basket
        w.support[Item::Popcorn.slot()] = Support::In(Item::Basket);
        w.support[Item::Butter.slot()] = Support::In(Item::Basket);
        progress.update(&w, 1);
        assert_eq!(progress.completed(), 0);
        assert!(progress.goal_reached(&w));
        w.held = Some(Item::Butter);
        w.support[Item::Butter.slot()] = Support::Held;
        assert!(!progress.goal_reached(&w), "held is not in the basket");
    }

    #[test]
    fn at_rest_is_near_home_and_off_the_button() {
        let b = Item::Button;
        let mut w = World::new(0.0);
        let rest = Check::AtRest { within_m: 0.03 };
        assert!(rest.holds(&w), "the arm starts at home");
        w.tcp += Vector3::new(0.0, 0.0, 0.05);
        assert!(!rest.holds(&w));
        assert_eq!(rest.subject(), None);
        assert_eq!(Check::PressesExactly(2).subject(), Some(Item::Button));
        assert!(Check::PressesExactly(2).is_history() && Check::PoursAtLeast(b, 1).is_history());
        assert!(!rest.is_history() && !Check::Holding(b).is_history());
    }
}
