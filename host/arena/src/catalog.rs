//! Everything the arena can put on the table, each with a fixed slot in the policy's observation.
//!
//! Objects can be grasped and moved; fixtures stay where the layout puts them (a door handle slides
//! along its rail). The slot index of an item is its position in [`Item::ALL`], so a policy trained
//! on one task reads the same entries for "butter" in every other.

use serde::{Deserialize, Serialize};

/// A named thing in the scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Item {
    Butter,
    ChocolatePudding,
    CreamCheese,
    Cookies,
    Popcorn,
    TomatoSauce,
    Milk,
    RedBlock,
    GreenBlock,
    BlueBlock,
    Plate1,
    Plate2,
    Basket,
    Cabinet1,
    Cabinet2,
    Microwave,
    MicrowaveDoor,
    Drawer1,
    Drawer2,
    Drawer3,
    BowlDrainer,
    Frypan,
    Button,
    Pad1,
    Pad2,
    Pad3,
    Tray,
    CueCard,
}

/// Number of items, and so of object slots in the policy's observation.
pub const ITEM_COUNT: usize = 28;

/// What kind of thing an item is, with the geometry the interaction rules need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// Graspable. `half_height_m`: its grasp point (centre) sits this far above what supports it.
    Object { half_height_m: f64, pourable: bool },
    /// Holds what is released over its footprint. `floor_m`: height of its inner floor above the
    /// table; `rim_m`: height of its rim. `occluding`: its walls hide what lies inside from the
    /// scene camera (the wrist camera still sees in from above the opening). `door`: the item whose
    /// rail must be at least half open for the inside to be reachable and visible.
    Container {
        half_extent_m: [f64; 2],
        floor_m: f64,
        rim_m: f64,
        occluding: bool,
        door: Option<Item>,
    },
    /// A handle on a rail (a door or drawer): grasp it and pull along `axis` up to `travel_m`.
    Handle { axis: [f64; 3], travel_m: f64 },
    /// A push button: a press is the fingertip `PRESS_DEPTH_M` below `top_m` within `radius_m`.
    Button { radius_m: f64, top_m: f64 },
    /// A marked place on the table (a pad) or a card; nothing rests "in" it.
    Marker,
}

impl Item {
    pub const ALL: [Item; ITEM_COUNT] = [
        Item::Butter,
        Item::ChocolatePudding,
        Item::CreamCheese,
        Item::Cookies,
        Item::Popcorn,
        Item::TomatoSauce,
        Item::Milk,
        Item::RedBlock,
        Item::GreenBlock,
        Item::BlueBlock,
        Item::Plate1,
        Item::Plate2,
        Item::Basket,
        Item::Cabinet1,
        Item::Cabinet2,
        Item::Microwave,
        Item::MicrowaveDoor,
        Item::Drawer1,
        Item::Drawer2,
        Item::Drawer3,
        Item::BowlDrainer,
        Item::Frypan,
        Item::Button,
        Item::Pad1,
        Item::Pad2,
        Item::Pad3,
        Item::Tray,
        Item::CueCard,
    ];

    /// The item's slot in the policy observation and index in per-item tables.
    pub fn slot(self) -> usize {
        self as usize
    }

    /// The symbolic name programs use ("butter", "plate 2", "microwave door").
    pub fn name(self) -> &'static str {
        match self {
            Item::Butter => "butter",
            Item::ChocolatePudding => "chocolate pudding",
            Item::CreamCheese => "cream cheese",
            Item::Cookies => "cookies",
            Item::Popcorn => "popcorn",
            Item::TomatoSauce => "tomato sauce",
            Item::Milk => "milk",
            Item::RedBlock => "red block",
            Item::GreenBlock => "green block",
            Item::BlueBlock => "blue block",
            Item::Plate1 => "plate 1",
            Item::Plate2 => "plate 2",
            Item::Basket => "basket",
            Item::Cabinet1 => "cabinet 1",
            Item::Cabinet2 => "cabinet 2",
            Item::Microwave => "microwave",
            Item::MicrowaveDoor => "microwave door",
            Item::Drawer1 => "drawer 1",
            Item::Drawer2 => "drawer 2",
            Item::Drawer3 => "drawer 3",
            Item::BowlDrainer => "bowl drainer",
            Item::Frypan => "frypan",
            Item::Button => "button",
            Item::Pad1 => "pad 1",
            Item::Pad2 => "pad 2",
            Item::Pad3 => "pad 3",
            Item::Tray => "tray",
            Item::CueCard => "cue card",
        }
    }

    /// Look an item up by its symbolic name.
    pub fn from_name(name: &str) -> Option<Item> {
        Item::ALL.into_iter().find(|i| i.name() == name)
    }

    pub fn kind(self) -> Kind {
        let box_container = |occluding| Kind::Container {
            half_extent_m: [0.045, 0.045],
            floor_m: 0.005,
            rim_m: 0.06,
            occluding,
            door: None,
        };
        match self {
            Item::Butter | Item::CreamCheese => Kind::Object {
                half_height_m: 0.015,
                pourable: false,
            },
            Item::ChocolatePudding | Item::Popcorn => Kind::Object {
                half_height_m: 0.02,
                pourable: false,
            },
            Item::Cookies => Kind::Object {
                half_height_m: 0.012,
                pourable: false,
            },
            Item::TomatoSauce | Item::Milk => Kind::Object {
                half_height_m: 0.04,
                pourable: true,
            },
            Item::RedBlock | Item::GreenBlock | Item::BlueBlock => Kind::Object {
                half_height_m: 0.015,
                pourable: false,
            },
            // Plates stand on the table: what lies on them is in view (RoboMemArena).
            Item::Plate1 | Item::Plate2 => Kind::Container {
                half_extent_m: [0.05, 0.05],
                floor_m: 0.01,
                rim_m: 0.02,
                occluding: false,
                door: None,
            },
            // An open basket shows its contents (RoboMemArena).
            Item::Basket => box_container(false),
            // The cabinets are open-top boxes without a door: their walls hide the contents from
            // the scene camera; the wrist camera sees in from above (`World::visible`).
            Item::Cabinet1 | Item::Cabinet2 => box_container(true),
            Item::Microwave => Kind::Container {
                half_extent_m: [0.045, 0.045],
                floor_m: 0.01,
                rim_m: 0.07,
                occluding: false,
                door: Some(Item::MicrowaveDoor),
            },
            Item::MicrowaveDoor => Kind::Handle {
                axis: [0.0, 1.0, 0.0],
                travel_m: 0.08,
            },
            Item::Drawer1 | Item::Drawer2 | Item::Drawer3 => Kind::Handle {
                axis: [-1.0, 0.0, 0.0],
                travel_m: 0.06,
            },
            Item::BowlDrainer => Kind::Container {
                half_extent_m: [0.05, 0.05],
                floor_m: 0.01,
                rim_m: 0.05,
                occluding: false,
                door: None,
            },
            Item::Frypan => Kind::Container {
                half_extent_m: [0.05, 0.05],
                floor_m: 0.01,
                rim_m: 0.03,
                occluding: false,
                door: None,
            },
            Item::Tray => Kind::Container {
                half_extent_m: [0.04, 0.04],
                floor_m: 0.005,
                rim_m: 0.015,
                occluding: false,
                door: None,
            },
            Item::Button => Kind::Button {
                radius_m: 0.02,
                top_m: 0.03,
            },
            Item::Pad1 | Item::Pad2 | Item::Pad3 | Item::CueCard => Kind::Marker,
        }
    }

    pub fn is_object(self) -> bool {
        matches!(self.kind(), Kind::Object { .. })
    }

    /// Colour in the rendered frame, RGB.
    pub fn colour(self) -> [u8; 3] {
        match self {
            Item::Butter => [240, 220, 90],
            Item::ChocolatePudding => [110, 60, 30],
            Item::CreamCheese => [235, 235, 245],
            Item::Cookies => [200, 140, 70],
            Item::Popcorn => [250, 240, 200],
            Item::TomatoSauce => [200, 30, 30],
            Item::Milk => [250, 250, 250],
            Item::RedBlock => [220, 40, 40],
            Item::GreenBlock => [40, 170, 60],
            Item::BlueBlock => [40, 80, 220],
            Item::Plate1 | Item::Plate2 => [210, 210, 215],
            Item::Basket => [170, 120, 60],
            Item::Cabinet1 | Item::Cabinet2 => [120, 90, 70],
            Item::Microwave => [60, 60, 70],
            Item::MicrowaveDoor => [30, 30, 35],
            Item::Drawer1 | Item::Drawer2 | Item::Drawer3 => [150, 110, 80],
            Item::BowlDrainer => [170, 190, 200],
            Item::Frypan => [40, 40, 40],
            Item::Button => [230, 60, 160],
            Item::Pad1 | Item::Pad2 | Item::Pad3 => [150, 150, 150],
            Item::Tray => [100, 130, 160],
            Item::CueCard => [255, 255, 255],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_names_and_lookup_agree() {
        for (i, item) in Item::ALL.iter().enumerate() {
            assert_eq!(item.slot(), i);
            assert_eq!(Item::from_name(item.name()), Some(*item));
        }
        assert_eq!(Item::from_name("toaster"), None);
    }
}
