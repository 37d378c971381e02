//! An episode's initial layout, stages and goal, drawn from its task and seed.
//!
//! Layouts are a nominal scene per task plus seeded jitter (ChaCha8, seeded from the seed and the
//! task id). Occlusion and real-robot tasks draw discrete layouts instead (which spot, which colour,
//! which pad), with no jitter: two episodes then differ only in what must be remembered, which is
//! what makes the cross-episode aliasing witnesses exact.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng, seq::SliceRandom};
use rand_chacha::ChaCha8Rng;

use crate::{
    catalog::{Item, Kind},
    physics::Physics,
    stage::{Check, Stage},
    tasks::{Task, TaskKind},
};

/// Steps during which a cue card is on the table (then it is removed).
pub const CUE_STEPS: u32 = 15;

/// The button task's rest: the TCP within this of the home pose's TCP, metres.
const REST_WITHIN_M: f64 = 0.03;

/// What a cue card shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cue {
    Colour(Item),
    Count(u32),
}

impl Cue {
    /// The text perception reads off the card: a colour word or a number.
    pub fn text(self) -> String {
        match self {
            Cue::Colour(block) => block.name().trim_end_matches(" block").to_string(),
            Cue::Count(n) => n.to_string(),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Setup {
    pub placements: Vec<(Item, [f64; 2], Option<Item>)>,
    pub stages: Vec<Stage>,
    /// The goal predicate's checks (TSR), see [`Progress`](crate::stage::Progress).
    pub goal: Vec<Check>,
    /// The goal holds only once this many ordered stages are complete (the history a final state
    /// cannot show: a sequence's order, a block that went to the tray and came back).
    pub goal_after_stages: usize,
    pub cue: Option<Cue>,
    pub pour_targets: Vec<Item>,
    /// The task state that must be remembered, by name (for reports and the aliasing tests).
    pub hidden: BTreeMap<String, String>,
    /// Where the expert drops each transferred object, in order.
    pub drops: Vec<[f64; 2]>,
    /// The place to return to (occlusion: where the first object was; put-back: the pad).
    pub origin: [f64; 2],
    /// Observe-and-pick: the block to pick.
    pub target: Option<Item>,
}

const MICROWAVE_XY: [f64; 2] = [0.22, -0.11];
const SPOTS: [[f64; 2]; 3] = [[0.18, 0.06], [0.245, 0.06], [0.21, 0.13]];
const PADS: [(Item, [f64; 2]); 3] = [
    (Item::Pad1, [0.18, 0.10]),
    (Item::Pad2, [0.19, 0.0]),
    (Item::Pad3, [0.18, -0.10]),
];

fn rng_for(task: &Task, seed: u64) -> ChaCha8Rng {
    // FNV-1a of the id, so that two tasks with the same seed do not share a layout draw
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in task.id.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    ChaCha8Rng::seed_from_u64(h ^ seed.wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

fn jitter(rng: &mut ChaCha8Rng, xy: [f64; 2], m: f64) -> [f64; 2] {
    [
        xy[0] + rng.random_range(-m..=m),
        xy[1] + rng.random_range(-m..=m),
    ]
}

fn add(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

/// Offsets of up to four objects inside a 9 cm container.
const SLOTS_IN_CONTAINER: [[f64; 2]; 4] = [
    [-0.018, -0.015],
    [0.018, 0.015],
    [-0.018, 0.02],
    [0.018, -0.02],
];

impl Setup {
    /// The layout of `task`'s episode `seed` under the episode's `physics` (the objects' sizes).
    pub fn new(task: &Task, seed: u64, physics: &Physics) -> Self {
        let mut rng = rng_for(task, seed);
        let mut s = Setup {
            placements: Vec::new(),
            stages: Vec::new(),
            goal: Vec::new(),
            goal_after_stages: 0,
            cue: None,
            pour_targets: Vec::new(),
            hidden: BTreeMap::new(),
            drops: Vec::new(),
            origin: [0.0, 0.0],
            target: None,
        };
        match &task.kind {
            TaskKind::Transfer {
                objects,
                from,
                to,
                ordered,
            } => {
                let from_xy = jitter(&mut rng, [0.21, 0.10], 0.006);
                let to_xy = jitter(&mut rng, [0.21, -0.10], 0.006);
                s.placements.push((*from, from_xy, None));
                s.placements.push((*to, to_xy, None));
                for (k, o) in objects.iter().enumerate() {
                    let slot = SLOTS_IN_CONTAINER[k % SLOTS_IN_CONTAINER.len()];
                    s.placements.push((
                        *o,
                        jitter(&mut rng, add(from_xy, slot), 0.004),
                        Some(*from),
                    ));
                    s.drops.push(add(to_xy, slot));
                    s.stages
                        .push(Stage::new(format!("pick {}", o.name()), Check::Holding(*o)));
                    s.stages.push(Stage::new(
                        format!("place {} in {}", o.name(), to.name()),
                        Check::Inside(*o, *to),
                    ));
                    s.goal.push(Check::Inside(*o, *to));
                }
                // Goal: every object in the destination, not held. A sequence also asks for its
                // ordered stages: object k+1 counts as picked and placed only after object k was
                // placed, so the goal holds only if they went in in the listed order.
                if *ordered {
                    s.goal_after_stages = s.stages.len();
                }
                s.hidden.insert("objects".into(), objects.len().to_string());
            }
            TaskKind::Pour {
                first,
                bottle,
                target,
                pours,
                finally,
            } => {
                let target_xy = jitter(&mut rng, [0.235, 0.0], 0.008);
                let bottle_xy = jitter(
                    &mut rng,
                    if first.is_some() {
                        [0.225, 0.125]
                    } else {
                        [0.19, 0.10]
                    },
                    0.006,
                );
                let finally_xy = jitter(&mut rng, [0.20, -0.11], 0.006);
                s.placements.push((*target, target_xy, None));
                s.placements.push((*bottle, bottle_xy, None));
                s.placements.push((*finally, finally_xy, None));
                if let Some(f) = first {
                    s.placements
                        .push((*f, jitter(&mut rng, [0.175, 0.10], 0.006), None));
                    s.stages
                        .push(Stage::new(format!("pick {}", f.name()), Check::Holding(*f)));
                    s.stages.push(Stage::new(
                        format!("place {} in {}", f.name(), target.name()),
                        Check::Inside(*f, *target),
                    ));
                    s.goal.push(Check::Inside(*f, *target));
                }
                s.stages.push(Stage::new(
                    format!("pick {}", bottle.name()),
                    Check::Holding(*bottle),
                ));
                for k in 1..=*pours {
                    s.stages.push(Stage::new(
                        format!("pour {k}"),
                        Check::PoursAtLeast(*target, k),
                    ));
                }
                s.stages.push(Stage::new(
                    format!("place {} in {}", bottle.name(), finally.name()),
                    Check::Inside(*bottle, *finally),
                ));
                s.goal.push(Check::PoursExactly(*target, *pours));
                s.goal.push(Check::Inside(*bottle, *finally));
                s.pour_targets.push(*target);
                s.hidden.insert("pours".into(), pours.to_string());
            }
            TaskKind::Microwave { first, second } => {
                s.placements.push((Item::Microwave, MICROWAVE_XY, None));
                let Kind::Container { half_extent_m, .. } = Item::Microwave.kind() else {
                    unreachable!()
                };
                s.placements.push((
                    Item::MicrowaveDoor,
                    [MICROWAVE_XY[0], MICROWAVE_XY[1] + half_extent_m[1]],
                    Some(Item::Microwave),
                ));
                let mut spots = SPOTS;
                spots.shuffle(&mut rng);
                s.placements.push((*first, spots[0], None));
                s.placements.push((*second, spots[1], None));
                s.origin = spots[0];
                let door = Item::MicrowaveDoor;
                s.stages
                    .push(Stage::new("open microwave", Check::Opened(door)));
                s.stages.push(Stage::new(
                    format!("pick {}", first.name()),
                    Check::Holding(*first),
                ));
                s.stages.push(Stage::new(
                    format!("place {} in microwave", first.name()),
                    Check::Inside(*first, Item::Microwave),
                ));
                s.stages.push(Stage::new(
                    format!("pick {}", second.name()),
                    Check::Holding(*second),
                ));
                let back = Check::RestingNear {
                    item: *second,
                    xy_m: spots[0],
                    radius_m: 0.03,
                };
                s.stages.push(Stage::new(
                    format!("place {} where {} was", second.name(), first.name()),
                    back.clone(),
                ));
                s.stages
                    .push(Stage::new("close microwave", Check::Shut(door)));
                s.goal.extend([
                    Check::Inside(*first, Item::Microwave),
                    back,
                    Check::Shut(door),
                ]);
                s.hidden.insert(
                    "origin".into(),
                    format!("{:.3},{:.3}", spots[0][0], spots[0][1]),
                );
            }
            TaskKind::ObservePick => {
                let mut blocks = [Item::RedBlock, Item::GreenBlock, Item::BlueBlock];
                blocks.shuffle(&mut rng);
                let target = blocks[rng.random_range(0..3)];
                for ((pad, xy), block) in PADS.iter().zip(blocks) {
                    s.placements.push((*pad, *xy, None));
                    s.placements.push((block, *xy, None));
                    if block != target {
                        let half_height_m = physics.half_height(block);
                        s.goal
                            .push(Check::Untouched(block, [xy[0], xy[1], half_height_m]));
                    }
                }
                s.placements.push((Item::CueCard, [0.29, 0.12], None));
                s.cue = Some(Cue::Colour(target));
                s.target = Some(target);
                s.stages.push(Stage::new(
                    format!("pick {}", target.name()),
                    Check::Holding(target),
                ));
                s.stages.push(Stage::new(
                    format!("lift {}", target.name()),
                    Check::Lifted(target, 0.08),
                ));
                s.goal.push(Check::Lifted(target, 0.08));
                s.hidden.insert("cue".into(), target.name().into());
            }
            TaskKind::PressCount { min, max } => {
                let n = rng.random_range(*min..=(*max).max(*min));
                s.placements.push((Item::Button, [0.22, 0.0], None));
                s.placements.push((Item::CueCard, [0.29, 0.12], None));
                s.cue = Some(Cue::Count(n));
                for k in 1..=n {
                    s.stages
                        .push(Stage::new(format!("press {k}"), Check::PressesAtLeast(k)));
                }
                // Goal: exactly n presses and the arm back at rest, so that passing through n
                // presses on the way to more is not a finished task.
                s.goal.push(Check::PressesExactly(n));
                s.goal.push(Check::AtRest {
                    within_m: REST_WITHIN_M,
                });
                s.hidden.insert("cue".into(), n.to_string());
            }
            TaskKind::PutBack => {
                let (pad, xy) = PADS[rng.random_range(0..3)];
                for (p, pxy) in PADS {
                    s.placements.push((p, pxy, None));
                }
                s.placements.push((Item::Tray, [0.26, 0.0], None));
                s.placements.push((Item::RedBlock, xy, None));
                s.origin = xy;
                let block = Item::RedBlock;
                let back = Check::RestingNear {
                    item: block,
                    xy_m: xy,
                    radius_m: 0.02,
                };
                s.stages
                    .push(Stage::new("pick red block", Check::Holding(block)));
                s.stages.push(Stage::new(
                    "place red block in tray",
                    Check::Inside(block, Item::Tray),
                ));
                s.stages
                    .push(Stage::new("pick red block again", Check::Holding(block)));
                s.stages.push(Stage::new(
                    format!("put red block back on {}", pad.name()),
                    back.clone(),
                ));
                // Goal: the block back on its pad, not held, after it went to the tray (without the
                // first two stages the untouched start would already be "back").
                s.goal.push(back);
                s.goal_after_stages = 2;
                s.hidden.insert("origin".into(), pad.name().into());
            }
        }
        s
    }
}
