//! Stages and their ground-truth checks.
//!
//! A task's stages are ordered; the arena advances through them as each check first holds (the
//! RoboMemArena rule: a stage counts only once every earlier stage has). CSR is the share of stages
//! completed, TSR whether the final goal holds: every stage done and every goal check true now
//! (objects still where they belong, counts exact).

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
        }
    }
}

fn rail_fraction(w: &World, handle: Item) -> f64 {
    match handle.kind() {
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
    /// Stages completed in order; `done_at[k]` is the step at which stage k completed.
    pub done_at: Vec<u32>,
}

impl Progress {
    pub fn new(stages: Vec<Stage>, goal: Vec<Check>) -> Self {
        Self {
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

    pub fn goal_reached(&self, w: &World) -> bool {
        self.completed() == self.stages.len() && self.goal.iter().all(|c| c.holds(w))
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
}
