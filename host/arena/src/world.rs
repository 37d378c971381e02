//! The world state and its physics-lite: kinematic arm, grasp by capture, release into whatever lies
//! below, pours, presses, handles on rails. No physics engine: every rule is a few lines a test can
//! check and a learned policy can satisfy.
//!
//! | rule | condition | effect |
//! |---|---|---|
//! | grasp | the opening falls below `CLOSE_BELOW` with a graspable point within `CAPTURE_M` of the TCP | the item moves with the TCP |
//! | release | the opening rises above `OPEN_ABOVE` | an object drops into the container below (if its door is open), else onto it or the table |
//! | pour | a held pourable object turned more than the episode's `pour_tilt_rad` (wrist roll since the grasp) within `POUR_RADIUS_M` of a pour target, for `POUR_STEPS` steps | one pour counted; re-arms once turned back below `rearm_tilt_rad` |
//! | press | the TCP the episode's `press_depth_m` below the button top, within its radius | one press counted; re-arms once `rearm_lift_m` above the top |
//! | rail | a held handle | its opening is the TCP's travel along the rail, clamped to 0..travel |
//!
//! The constants named in lower case, the objects' sizes, the button's top and the handles' travel
//! are the episode's [`Physics`] (nominal, or varied per episode); every rule here, the stage
//! checks and the experts read them through [`World::kind`] and `World::physics`.
//! | visibility | an object inside a container whose door is less than half open, or inside an occluding container (the cabinets) unless the TCP is over its opening within `WRIST_VIEW_ABOVE_RIM_M` of the rim (the wrist camera looks in) | hidden from every camera; everything else present is in view (objects on plates, in the basket, tray, frypan, drainer, an open microwave) |

use hymes_so101::{
    Action, HOME_RAD, MAX_ACTION_STEP_RAD, gripper_opening, limit_step, tcp_position,
};
use nalgebra::Vector3;

use crate::{
    catalog::{ITEM_COUNT, Item, Kind},
    physics::Physics,
};

pub(crate) const CLOSE_BELOW: f64 = 0.35;
pub(crate) const OPEN_ABOVE: f64 = 0.5;
pub(crate) const CAPTURE_M: f64 = 0.025;
pub(crate) const POUR_RADIUS_M: f64 = 0.06;
pub(crate) const POUR_STEPS: u32 = 10;
/// The wrist (eye-in-hand) camera sees into an open-top occluding container while the TCP is over
/// its opening and at most this far above its rim, metres.
pub(crate) const WRIST_VIEW_ABOVE_RIM_M: f64 = 0.12;

/// What holds an object up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Support {
    Table,
    /// Inside a container.
    In(Item),
    /// On top of a container whose door was shut.
    OnTop(Item),
    Held,
}

/// The full simulator state. Positions are metres in the robot base frame.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct World {
    pub present: [bool; ITEM_COUNT],
    /// Objects: grasp point. Containers: centre of the opening at rim height. Markers: centre on
    /// the table. Handles: the handle now. Buttons: centre of the top.
    pub pos: [Vector3<f64>; ITEM_COUNT],
    pub support: [Support; ITEM_COUNT],
    /// Handles: the position when shut.
    pub handle_closed: [Vector3<f64>; ITEM_COUNT],
    /// Handles: how far open, metres.
    pub rail_m: [f64; ITEM_COUNT],
    /// Pours counted over each pour target.
    pub pours: [u32; ITEM_COUNT],
    pub pour_targets: Vec<Item>,
    pub presses: u32,
    pub held: Option<Item>,
    grasp_offset: Vector3<f64>,
    grasp_roll_rad: f64,
    pour_timer: u32,
    pour_armed: bool,
    press_armed: bool,
    /// Joint positions: five arm joints then the jaw, radians.
    pub q: Action,
    pub tcp: Vector3<f64>,
    pub opening: f64,
    /// The episode's physical constants.
    pub physics: Physics,
}

impl World {
    /// A world at the nominal constants.
    #[cfg(test)]
    pub fn new(jaw_rad: f64) -> Self {
        Self::with_physics(jaw_rad, Physics::nominal())
    }

    /// An empty world under `physics`, the arm at home with the jaw at `jaw_rad`.
    pub fn with_physics(jaw_rad: f64, physics: Physics) -> Self {
        let q = [
            HOME_RAD[0],
            HOME_RAD[1],
            HOME_RAD[2],
            HOME_RAD[3],
            HOME_RAD[4],
            jaw_rad,
        ];
        Self {
            present: [false; ITEM_COUNT],
            pos: [Vector3::zeros(); ITEM_COUNT],
            support: [Support::Table; ITEM_COUNT],
            handle_closed: [Vector3::zeros(); ITEM_COUNT],
            rail_m: [0.0; ITEM_COUNT],
            pours: [0; ITEM_COUNT],
            pour_targets: Vec::new(),
            presses: 0,
            held: None,
            grasp_offset: Vector3::zeros(),
            grasp_roll_rad: 0.0,
            pour_timer: 0,
            pour_armed: true,
            press_armed: true,
            tcp: tcp_position(&HOME_RAD),
            opening: gripper_opening(jaw_rad),
            q,
            physics,
        }
    }

    /// The item's geometry in this episode (its size, travel or top under [`Physics`]).
    pub fn kind(&self, item: Item) -> Kind {
        self.physics.kind(item)
    }

    /// Put an item into the scene. Objects rest on the table (or in `container`) at `xy`.
    pub fn place(&mut self, item: Item, xy: [f64; 2], container: Option<Item>) {
        let i = item.slot();
        self.present[i] = true;
        match self.kind(item) {
            Kind::Object { half_height_m, .. } => {
                let floor = match container.map(Item::kind) {
                    Some(Kind::Container { floor_m, .. }) => floor_m,
                    _ => 0.0,
                };
                self.pos[i] = Vector3::new(xy[0], xy[1], floor + half_height_m);
                self.support[i] = container.map_or(Support::Table, Support::In);
            }
            Kind::Button { top_m, .. } => self.pos[i] = Vector3::new(xy[0], xy[1], top_m),
            Kind::Handle { .. } => {
                self.pos[i] = Vector3::new(xy[0], xy[1], container_rim(container));
                self.handle_closed[i] = self.pos[i];
            }
            Kind::Container { rim_m, .. } => self.pos[i] = Vector3::new(xy[0], xy[1], rim_m),
            Kind::Marker => self.pos[i] = Vector3::new(xy[0], xy[1], 0.0),
        }
    }

    /// Whether a container's door (if any) is at least half open.
    pub fn door_open(&self, container: Item) -> bool {
        match container.kind() {
            Kind::Container {
                door: Some(door), ..
            } => match self.kind(door) {
                Kind::Handle { travel_m, .. } => self.rail_m[door.slot()] >= 0.5 * travel_m,
                _ => true,
            },
            _ => true,
        }
    }

    /// Whether any camera shows the item now: the one visibility function behind the policy's
    /// observation, the camera view perception reads and the rendered frame (RoboMemArena's
    /// rule: open containers show their contents, closed ones hide them).
    ///
    /// An absent item is not in view. An object inside a container with a door less than half
    /// open is hidden. An object inside an occluding container (an open-top cabinet) is hidden
    /// from the scene camera, and in view only while the wrist camera looks in: the TCP over the
    /// container's opening (within its half extents in x and y) and no higher than
    /// `WRIST_VIEW_ABOVE_RIM_M` above its rim. Everything else present is in view.
    pub fn visible(&self, item: Item) -> bool {
        let i = item.slot();
        if !self.present[i] {
            return false;
        }
        match self.support[i] {
            Support::In(c) if item.is_object() => match c.kind() {
                Kind::Container {
                    occluding,
                    half_extent_m,
                    rim_m,
                    ..
                } => {
                    if !self.door_open(c) {
                        return false;
                    }
                    if !occluding {
                        return true;
                    }
                    let opening = self.pos[c.slot()];
                    (self.tcp.x - opening.x).abs() <= half_extent_m[0]
                        && (self.tcp.y - opening.y).abs() <= half_extent_m[1]
                        && self.tcp.z <= rim_m + WRIST_VIEW_ABOVE_RIM_M
                }
                _ => true,
            },
            _ => true,
        }
    }

    /// Whether a grasp can reach the object: not shut inside a container with a door.
    pub fn reachable(&self, item: Item) -> bool {
        match self.support[item.slot()] {
            Support::In(c) => self.door_open(c),
            _ => true,
        }
    }

    /// Advance one control step under a joint-position command.
    pub fn step(&mut self, command: &Action) {
        self.q = limit_step(&self.q, command, &MAX_ACTION_STEP_RAD);
        let arm = [self.q[0], self.q[1], self.q[2], self.q[3], self.q[4]];
        self.tcp = tcp_position(&arm);
        let previous = self.opening;
        self.opening = gripper_opening(self.q[5]);
        self.carry();
        if self.held.is_none() && previous >= CLOSE_BELOW && self.opening < CLOSE_BELOW {
            self.grasp();
        } else if self.held.is_some() && self.opening > OPEN_ABOVE {
            self.release();
        }
        self.pour();
        self.press();
    }

    fn carry(&mut self) {
        let Some(item) = self.held else { return };
        let i = item.slot();
        match self.kind(item) {
            Kind::Handle { axis, travel_m } => {
                let axis = Vector3::from(axis);
                let along = (self.tcp - self.handle_closed[i])
                    .dot(&axis)
                    .clamp(0.0, travel_m);
                self.rail_m[i] = along;
                self.pos[i] = self.handle_closed[i] + axis * along;
            }
            _ => self.pos[i] = self.tcp + self.grasp_offset,
        }
    }

    fn grasp(&mut self) {
        let mut best: Option<(f64, Item)> = None;
        for item in Item::ALL {
            let graspable = match item.kind() {
                Kind::Object { .. } => self.reachable(item),
                Kind::Handle { .. } => true,
                _ => false,
            };
            let d = (self.pos[item.slot()] - self.tcp).norm();
            if self.present[item.slot()]
                && graspable
                && d < CAPTURE_M
                && best.is_none_or(|b| d < b.0)
            {
                best = Some((d, item));
            }
        }
        if let Some((_, item)) = best {
            self.held = Some(item);
            self.grasp_offset = self.pos[item.slot()] - self.tcp;
            self.grasp_roll_rad = self.q[4];
            self.support[item.slot()] = Support::Held;
            self.pour_armed = true;
            self.pour_timer = 0;
        }
    }

    fn release(&mut self) {
        let Some(item) = self.held.take() else { return };
        let i = item.slot();
        let Kind::Object { half_height_m, .. } = self.kind(item) else {
            return;
        };
        let (x, y) = (self.pos[i].x, self.pos[i].y);
        let below = Item::ALL.into_iter().find(|c| {
            self.present[c.slot()]
                && matches!(c.kind(), Kind::Container { half_extent_m, .. }
                    if (x - self.pos[c.slot()].x).abs() <= half_extent_m[0]
                        && (y - self.pos[c.slot()].y).abs() <= half_extent_m[1])
        });
        let (support, base) = match below.map(|c| (c, c.kind())) {
            Some((c, Kind::Container { floor_m, rim_m, .. })) => {
                if self.door_open(c) {
                    (Support::In(c), floor_m)
                } else {
                    (Support::OnTop(c), rim_m)
                }
            }
            _ => (Support::Table, 0.0),
        };
        self.support[i] = support;
        self.pos[i] = Vector3::new(x, y, base + half_height_m);
    }

    fn pour(&mut self) {
        let Some(item) = self.held else { return };
        if !matches!(item.kind(), Kind::Object { pourable: true, .. }) {
            return;
        }
        let tilt = (self.q[4] - self.grasp_roll_rad).abs();
        if tilt < self.physics.rearm_tilt_rad {
            self.pour_armed = true;
            self.pour_timer = 0;
            return;
        }
        let over = self.pour_targets.iter().copied().find(|t| {
            let p = self.pos[t.slot()];
            self.present[t.slot()]
                && (p.xy() - self.tcp.xy()).norm() < POUR_RADIUS_M
                && self.tcp.z > p.z
        });
        match over {
            Some(target) if self.pour_armed && tilt > self.physics.pour_tilt_rad => {
                self.pour_timer += 1;
                if self.pour_timer >= POUR_STEPS {
                    self.pours[target.slot()] += 1;
                    self.pour_armed = false;
                    self.pour_timer = 0;
                }
            }
            _ => self.pour_timer = 0,
        }
    }

    fn press(&mut self) {
        let b = Item::Button;
        let Kind::Button { radius_m, top_m } = self.kind(b) else {
            return;
        };
        if !self.present[b.slot()] {
            return;
        }
        let centre = self.pos[b.slot()];
        let within = (self.tcp.xy() - centre.xy()).norm() < radius_m;
        if within && self.tcp.z < top_m - self.physics.press_depth_m && self.press_armed {
            self.presses += 1;
            self.press_armed = false;
        } else if self.tcp.z > top_m + self.physics.rearm_lift_m {
            self.press_armed = true;
        }
    }
}

fn container_rim(container: Option<Item>) -> f64 {
    match container.map(Item::kind) {
        Some(Kind::Container { rim_m, .. }) => rim_m,
        _ => 0.03,
    }
}

#[cfg(test)]
mod tests {
    use hymes_so101::{GRIPPER_JAW_LIMITS_RAD, HOME_RAD, IkOptions, ik, jaw_rad_from_opening};

    use super::*;

    const OPEN: f64 = GRIPPER_JAW_LIMITS_RAD.1;
    const SHUT: f64 = GRIPPER_JAW_LIMITS_RAD.0;

    /// Drive the arm to put the TCP at `p` with the jaw at `jaw`, stepping until it arrives.
    fn go(w: &mut World, p: [f64; 3], jaw: f64) {
        let sol = ik(
            &Vector3::from(p),
            &HOME_RAD,
            &IkOptions {
                approach: None,
                ..IkOptions::default()
            },
        );
        assert!(sol.converged, "{p:?}");
        let q = sol.joints_rad;
        let target = [q[0], q[1], q[2], q[3], q[4], jaw];
        for _ in 0..200 {
            w.step(&target);
        }
    }

    fn with_roll(w: &mut World, roll: f64) {
        let mut t = w.q;
        t[4] = roll;
        for _ in 0..60 {
            w.step(&t);
        }
    }

    fn scene() -> World {
        let mut w = World::new(OPEN);
        w.place(Item::Butter, [0.22, 0.05], None);
        w.place(Item::Basket, [0.22, -0.1], None);
        w.place(Item::Microwave, [0.2, 0.1], None);
        w.place(Item::MicrowaveDoor, [0.2, 0.145], Some(Item::Microwave));
        w.place(Item::TomatoSauce, [0.18, -0.02], None);
        w.place(Item::Cookies, [0.26, -0.02], None);
        w.place(Item::Button, [0.26, 0.1], None);
        w.pour_targets.push(Item::Cookies);
        w
    }

    #[test]
    fn closing_within_capture_grasps_and_release_drops_into_the_container_below() {
        let mut w = scene();
        go(&mut w, [0.22, 0.05 + CAPTURE_M * 1.5, 0.015], OPEN);
        go(&mut w, [0.22, 0.05 + CAPTURE_M * 1.5, 0.015], SHUT);
        assert_eq!(w.held, None, "out of the capture radius");
        go(&mut w, [0.22, 0.05, 0.015], OPEN);
        go(&mut w, [0.22, 0.05, 0.015], SHUT);
        assert_eq!(w.held, Some(Item::Butter));
        go(&mut w, [0.22, -0.1, 0.09], SHUT);
        assert!(
            (w.pos[Item::Butter.slot()] - w.tcp).norm() < 1e-3,
            "carried"
        );
        go(&mut w, [0.22, -0.1, 0.09], jaw_rad_from_opening(0.8));
        assert_eq!(w.held, None);
        assert_eq!(w.support[Item::Butter.slot()], Support::In(Item::Basket));
        assert!(w.visible(Item::Butter), "an open basket shows its contents");
        assert!(w.reachable(Item::Butter));
    }

    #[test]
    fn cabinets_hide_their_contents_except_from_the_wrist_camera_above_them() {
        let mut w = World::new(OPEN);
        w.place(Item::Cabinet1, [0.21, 0.10], None);
        w.place(Item::Butter, [0.21, 0.10], Some(Item::Cabinet1));
        w.place(Item::Plate1, [0.21, -0.10], None);
        w.place(Item::CreamCheese, [0.21, -0.10], Some(Item::Plate1));
        assert!(
            !w.visible(Item::Butter),
            "from home the cabinet's walls hide it"
        );
        assert!(w.visible(Item::Cabinet1));
        assert!(
            w.visible(Item::CreamCheese),
            "a plate shows what lies on it"
        );
        let Kind::Container { rim_m, .. } = Item::Cabinet1.kind() else {
            unreachable!()
        };
        go(&mut w, [0.21, 0.10, rim_m + 0.08], OPEN);
        assert!(w.visible(Item::Butter), "the wrist camera looks in");
        go(
            &mut w,
            [0.21, 0.10, rim_m + WRIST_VIEW_ABOVE_RIM_M + 0.03],
            OPEN,
        );
        assert!(!w.visible(Item::Butter), "too high above the rim");
        go(&mut w, [0.21, 0.16, rim_m + 0.08], OPEN);
        assert!(!w.visible(Item::Butter), "beside the opening");
    }

    #[test]
    fn a_shut_microwave_hides_its_contents_even_from_above() {
        let mut w = scene();
        w.place(Item::Cookies, [0.2, 0.1], Some(Item::Microwave));
        assert!(!w.visible(Item::Cookies));
        go(&mut w, [0.2, 0.1, 0.12], OPEN);
        assert!(!w.visible(Item::Cookies), "the door is shut");
        w.rail_m[Item::MicrowaveDoor.slot()] = 0.05;
        assert!(w.visible(Item::Cookies), "more than half open");
    }

    #[test]
    fn a_shut_door_keeps_things_out_and_a_pulled_handle_opens_it() {
        let mut w = scene();
        go(&mut w, [0.22, 0.05, 0.015], OPEN);
        go(&mut w, [0.22, 0.05, 0.015], SHUT);
        go(&mut w, [0.2, 0.1, 0.12], SHUT);
        go(&mut w, [0.2, 0.1, 0.12], OPEN);
        assert_eq!(
            w.support[Item::Butter.slot()],
            Support::OnTop(Item::Microwave)
        );
        // grasp the handle and pull it along +y
        go(&mut w, [0.2, 0.145, 0.07], OPEN);
        go(&mut w, [0.2, 0.145, 0.07], SHUT);
        assert_eq!(w.held, Some(Item::MicrowaveDoor));
        go(&mut w, [0.2, 0.25, 0.07], SHUT);
        assert!(
            (w.rail_m[Item::MicrowaveDoor.slot()] - 0.08).abs() < 1e-9,
            "clamped at its travel"
        );
        assert!(w.door_open(Item::Microwave));
    }

    #[test]
    fn pours_count_once_per_tilt_and_only_over_a_target() {
        let mut w = scene();
        go(&mut w, [0.18, -0.02, 0.04], OPEN);
        go(&mut w, [0.18, -0.02, 0.04], SHUT);
        assert_eq!(w.held, Some(Item::TomatoSauce));
        // tilted away from the cookies: nothing
        go(&mut w, [0.18, -0.12, 0.12], SHUT);
        with_roll(&mut w, 1.3);
        assert_eq!(w.pours[Item::Cookies.slot()], 0);
        with_roll(&mut w, 0.0);
        go(&mut w, [0.26, -0.02, 0.12], SHUT);
        let roll = w.q[4];
        with_roll(&mut w, roll + 1.3);
        assert_eq!(
            w.pours[Item::Cookies.slot()],
            1,
            "one pour however long it is held"
        );
        with_roll(&mut w, roll);
        with_roll(&mut w, roll + 1.3);
        assert_eq!(w.pours[Item::Cookies.slot()], 2, "re-armed by turning back");
    }

    #[test]
    fn presses_count_on_the_way_down_and_rearm_once_lifted() {
        let mut w = scene();
        go(&mut w, [0.26, 0.1, 0.06], SHUT);
        go(&mut w, [0.26, 0.1, 0.01], SHUT);
        assert_eq!(w.presses, 1);
        go(&mut w, [0.26, 0.1, 0.04], SHUT);
        go(&mut w, [0.26, 0.1, 0.01], SHUT);
        assert_eq!(w.presses, 1, "not lifted far enough to re-arm");
        go(&mut w, [0.26, 0.1, 0.07], SHUT);
        go(&mut w, [0.26, 0.1, 0.01], SHUT);
        assert_eq!(w.presses, 2);
    }
}
