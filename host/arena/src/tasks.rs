//! The 15 tasks: the paper's 12 RoboMemArena tasks and its 3 SO-101 tasks, as a registry.
//!
//! A [`Task`] is a configuration: its [`TaskKind`] carries the parameters a generalisation table
//! varies (pour and press counts up to 4, three-object transfers), see [`Task::with_count`] and
//! [`Task::with_objects`]. [`Task::demo_variant`] is the configuration demonstrations are recorded
//! on: it never shows the evaluation's memory configurations (one pour, at most two presses).
//!
//! Visibility is RoboMemArena's (rule 1 of `EVALUATION.md`): plates, the basket, the tray, the
//! frypan and the drainer show what they hold; the cabinets hide it from the scene camera (the
//! wrist camera sees in from above); a shut microwave hides it. So the plate transfers and the
//! basket sequences leave their progress in plain sight (`tests/aliasing.rs` lists them), while
//! the cabinet transfer, the counts, the microwave's original spot, the removed cue and the
//! put-back pad must be remembered.
//!
//! Each task's goal predicate (TSR) describes the finished task, see `setup.rs`: every object in
//! its destination and not held; exactly N pours and the bottle in the drainer; exactly N presses
//! and the arm back at rest; the second object where the first was, the first inside, the door
//! shut; the right block lifted; the block back on its pad after the tray. A sequence's order and
//! the put-back's trip to the tray are history, kept by requiring the ordered stages that record
//! them.

use serde::Serialize;

use crate::catalog::Item;

/// The paper's task categories.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Category {
    Transferring,
    Counting,
    Sequence,
    Occlusion,
    Real,
}

impl Category {
    pub fn as_str(self) -> &'static str {
        match self {
            Category::Transferring => "transferring",
            Category::Counting => "counting",
            Category::Sequence => "sequence",
            Category::Occlusion => "occlusion",
            Category::Real => "real",
        }
    }
}

/// What a task asks, with its parameters.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum TaskKind {
    /// Move each object from `from` into `to`; `ordered`: in the listed order (sequence tasks).
    Transfer {
        objects: Vec<Item>,
        from: Item,
        to: Item,
        ordered: bool,
    },
    /// Optionally put `first` into the frypan, then pick `bottle`, pour over `target` `pours`
    /// times, then put the bottle into `finally`.
    Pour {
        first: Option<Item>,
        bottle: Item,
        target: Item,
        pours: u32,
        finally: Item,
    },
    /// Open the microwave, put `first` inside, put `second` where `first` was, close it.
    Microwave { first: Item, second: Item },
    /// A card shows a colour for the first steps; pick the block of that colour.
    ObservePick,
    /// A card shows a count (drawn in min..=max per episode); press the button that many times.
    PressCount { min: u32, max: u32 },
    /// Pick the block, put it in the tray, then put it back on the pad it came from.
    PutBack,
}

/// One task of the registry.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Task {
    /// Short kebab-case id.
    pub id: String,
    pub category: Category,
    /// Evaluation episodes (the paper's protocol); seeds 0..episodes.
    pub episodes: u32,
    pub instruction: String,
    pub kind: TaskKind,
    /// Control steps before the episode is cut off.
    pub step_limit: u32,
}

fn count_word(n: u32) -> String {
    match n {
        1 => "once".into(),
        2 => "twice".into(),
        n => format!("{n} times"),
    }
}

fn list(objects: &[Item]) -> String {
    let names: Vec<String> = objects
        .iter()
        .map(|o| format!("the {}", o.name()))
        .collect();
    match names.split_last() {
        Some((last, rest)) if !rest.is_empty() => format!("{} and {last}", rest.join(", ")),
        _ => names.concat(),
    }
}

impl TaskKind {
    fn instruction(&self) -> String {
        match self {
            TaskKind::Transfer {
                objects,
                from,
                to,
                ordered: false,
            } => {
                format!(
                    "move {} from {} to {}",
                    list(objects),
                    from.name(),
                    to.name()
                )
            }
            TaskKind::Transfer {
                objects,
                to,
                ordered: true,
                ..
            } => {
                let names: Vec<String> = objects
                    .iter()
                    .map(|o| format!("the {}", o.name()))
                    .collect();
                format!(
                    "put {} in the {}, in that order",
                    names.join(", then "),
                    to.name()
                )
            }
            TaskKind::Pour {
                first,
                bottle,
                target,
                pours,
                finally,
            } => {
                let pre = first.map_or(String::new(), |f| {
                    format!("put the {} in the frypan, ", f.name())
                });
                let over = if first.is_some() {
                    "it".to_string()
                } else {
                    format!("the {}", target.name())
                };
                format!(
                    "{pre}pour the {} over {over} {}, then put the {} in the {}",
                    bottle.name(),
                    count_word(*pours),
                    bottle.name(),
                    finally.name()
                )
            }
            TaskKind::Microwave { first, second } => format!(
                "open the microwave, put the {} inside, put the {} where the {} was, then close the microwave",
                first.name(),
                second.name(),
                first.name()
            ),
            TaskKind::ObservePick => {
                "look at the card, then pick up the block of the colour it shows".into()
            }
            TaskKind::PressCount { .. } => {
                "press the button as many times as the card shows".into()
            }
            TaskKind::PutBack => {
                "pick up the block, put it in the tray, then put it back where it was".into()
            }
        }
    }

    fn step_limit(&self) -> u32 {
        match self {
            TaskKind::Transfer { objects, .. } => 200 + 400 * objects.len() as u32,
            TaskKind::Pour { first, pours, .. } => {
                800 + 150 * pours + if first.is_some() { 400 } else { 0 }
            }
            TaskKind::Microwave { .. } => 2000,
            TaskKind::ObservePick => 600,
            TaskKind::PressCount { max, .. } => 400 + 120 * max,
            TaskKind::PutBack => 1400,
        }
    }
}

impl Task {
    fn new(id: &str, category: Category, episodes: u32, kind: TaskKind) -> Self {
        Self {
            id: id.into(),
            category,
            episodes,
            instruction: kind.instruction(),
            step_limit: kind.step_limit(),
            kind,
        }
    }

    /// Look a registry task up by id.
    pub fn by_id(id: &str) -> Option<Task> {
        registry().into_iter().find(|t| t.id == id)
    }

    /// The same task with another count: pours for counting tasks, presses (every episode) for the
    /// button task. Other tasks are returned unchanged. The id gets a `-x<n>` suffix.
    pub fn with_count(&self, n: u32) -> Task {
        let kind = match &self.kind {
            TaskKind::Pour {
                first,
                bottle,
                target,
                finally,
                ..
            } => TaskKind::Pour {
                first: *first,
                bottle: *bottle,
                target: *target,
                pours: n,
                finally: *finally,
            },
            TaskKind::PressCount { .. } => TaskKind::PressCount { min: n, max: n },
            other => {
                return Task {
                    kind: other.clone(),
                    ..self.clone()
                };
            }
        };
        Task {
            id: format!("{}-x{n}", self.id),
            ..Task::new(&self.id, self.category, self.episodes, kind)
        }
    }

    /// The same transfer with other objects (e.g. three). Other tasks are returned unchanged.
    pub fn with_objects(&self, objects: &[Item]) -> Task {
        let TaskKind::Transfer {
            from, to, ordered, ..
        } = &self.kind
        else {
            return self.clone();
        };
        let kind = TaskKind::Transfer {
            objects: objects.to_vec(),
            from: *from,
            to: *to,
            ordered: *ordered,
        };
        Task {
            id: format!("{}-{}obj", self.id, objects.len()),
            ..Task::new(&self.id, self.category, self.episodes, kind)
        }
    }

    /// The configuration demonstrations are recorded on: one pour, one or two presses.
    pub fn demo_variant(&self) -> Task {
        match &self.kind {
            TaskKind::Pour { .. } => Task {
                id: self.id.clone(),
                ..self.with_count(1)
            },
            TaskKind::PressCount { .. } => {
                let kind = TaskKind::PressCount { min: 1, max: 2 };
                Task::new(&self.id, self.category, self.episodes, kind)
            }
            _ => self.clone(),
        }
    }
}

/// Every text the arena instructs with, for a language-conditioned policy's vocabulary: each
/// task's instruction, its demo variant's, its counts 1..=9 and a three-object transfer's; every
/// stage name (the sub-instructions its demonstrations are labelled with; seeds 0..16 cover every
/// drawn pad and block); every item name; the digits and number words 1..9, once, twice and the
/// ordinals.
pub fn vocabulary_texts() -> Vec<String> {
    let mut tasks = Vec::new();
    for task in registry() {
        tasks.push(task.demo_variant());
        tasks.extend((1..=9).map(|n| task.with_count(n)));
        if let TaskKind::Transfer { objects, .. } = &task.kind {
            let mut three = objects.clone();
            three.extend(
                [
                    Item::ChocolatePudding,
                    Item::Butter,
                    Item::CreamCheese,
                    Item::Popcorn,
                ]
                .into_iter()
                .filter(|i| !objects.contains(i))
                .take(1),
            );
            tasks.push(task.with_objects(&three));
        }
        tasks.push(task);
    }
    let mut texts = Vec::new();
    for task in &tasks {
        texts.push(task.instruction.clone());
        for seed in 0..16 {
            texts.extend(
                crate::setup::Setup::new(task, seed, &crate::physics::Physics::nominal())
                    .stages
                    .iter()
                    .map(|s| s.name.clone()),
            );
        }
    }
    texts.extend(Item::ALL.iter().map(|i| i.name().to_string()));
    texts.extend((1..=9).map(|n| n.to_string()));
    texts.extend(
        [
            "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "once",
            "twice", "times", "first", "second", "third", "fourth", "fifth", "sixth", "seventh",
            "eighth", "ninth",
        ]
        .map(String::from),
    );
    texts
}

/// The 15 tasks in a stable order: transferring, counting, sequence, occlusion, real.
pub fn registry() -> Vec<Task> {
    use Category::*;
    use Item::*;
    let transfer = |objects: Vec<Item>, from, to| TaskKind::Transfer {
        objects,
        from,
        to,
        ordered: false,
    };
    let sequence = |objects: Vec<Item>| TaskKind::Transfer {
        objects,
        from: Cabinet1,
        to: Basket,
        ordered: true,
    };
    let pour = |first| TaskKind::Pour {
        first,
        bottle: TomatoSauce,
        target: if first.is_some() { Frypan } else { Cookies },
        pours: 2,
        finally: BowlDrainer,
    };
    let microwave = |first, second| TaskKind::Microwave { first, second };
    vec![
        Task::new(
            "transfer-pudding-butter-cabinet",
            Transferring,
            10,
            transfer(vec![ChocolatePudding, Butter], Cabinet1, Cabinet2),
        ),
        Task::new(
            "transfer-butter-cheese-plate",
            Transferring,
            10,
            transfer(vec![Butter, CreamCheese], Plate1, Plate2),
        ),
        Task::new(
            "transfer-pudding-cheese-plate",
            Transferring,
            10,
            transfer(vec![ChocolatePudding, CreamCheese], Plate1, Plate2),
        ),
        Task::new("count-sauce-cookies-drainer", Counting, 10, pour(None)),
        Task::new(
            "count-pudding-pour-drainer",
            Counting,
            10,
            pour(Some(ChocolatePudding)),
        ),
        Task::new(
            "count-butter-pour-drainer",
            Counting,
            10,
            pour(Some(Butter)),
        ),
        Task::new(
            "sequence-butter-popcorn-basket",
            Sequence,
            20,
            sequence(vec![Butter, Popcorn]),
        ),
        Task::new(
            "sequence-cheese-pudding-basket",
            Sequence,
            20,
            sequence(vec![CreamCheese, ChocolatePudding]),
        ),
        Task::new(
            "occlusion-cookies-chocolate-microwave",
            Occlusion,
            15,
            microwave(Cookies, ChocolatePudding),
        ),
        Task::new(
            "occlusion-butter-chocolate-microwave",
            Occlusion,
            15,
            microwave(Butter, ChocolatePudding),
        ),
        Task::new(
            "occlusion-cheese-popcorn-microwave",
            Occlusion,
            15,
            microwave(CreamCheese, Popcorn),
        ),
        Task::new(
            "occlusion-cookies-popcorn-microwave",
            Occlusion,
            15,
            microwave(Cookies, Popcorn),
        ),
        Task::new("real-observe-pick", Real, 10, TaskKind::ObservePick),
        // the paper ran 15 button trials (35 real trials in all); the protocol is 10 each
        Task::new(
            "real-button-count",
            Real,
            10,
            TaskKind::PressCount { min: 1, max: 3 },
        ),
        Task::new("real-put-back", Real, 10, TaskKind::PutBack),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_has_the_papers_protocol() {
        let tasks = registry();
        assert_eq!(tasks.len(), 15);
        let sim: u32 = tasks
            .iter()
            .filter(|t| t.category != Category::Real)
            .map(|t| t.episodes)
            .sum();
        assert_eq!(sim, 160);
        let real: u32 = tasks
            .iter()
            .filter(|t| t.category == Category::Real)
            .map(|t| t.episodes)
            .sum();
        assert_eq!(real, 30);
        let mut ids: Vec<&str> = tasks.iter().map(|t| t.id.as_str()).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), 15);
        assert!(
            ids.iter()
                .all(|id| id.chars().all(|c| c.is_ascii_lowercase() || c == '-'))
        );
    }

    #[test]
    fn variants_change_counts_and_objects() {
        let count = Task::by_id("count-sauce-cookies-drainer").expect("registered");
        assert!(count.instruction.contains("twice"));
        let four = count.with_count(4);
        assert!(four.instruction.contains("4 times"));
        assert_eq!(four.id, "count-sauce-cookies-drainer-x4");
        assert!(matches!(
            count.demo_variant().kind,
            TaskKind::Pour { pours: 1, .. }
        ));
        let transfer = Task::by_id("transfer-pudding-butter-cabinet").expect("registered");
        let three =
            transfer.with_objects(&[Item::ChocolatePudding, Item::Butter, Item::CreamCheese]);
        assert!(
            three
                .instruction
                .contains("the chocolate pudding, the butter and the cream cheese"),
            "{}",
            three.instruction
        );
        assert!(three.step_limit > transfer.step_limit);
    }
}
