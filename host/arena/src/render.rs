//! The RGB frame: the scene from a fixed camera behind and above the arm, drawn with tiny-skia.
//!
//! A fixed oblique projection (no perspective): image u grows to the robot's right (-y), image v
//! grows toward the robot and downward. Footprints are drawn as quadrilaterals with a front face up
//! to the rim, objects as discs, the arm as a polyline through its joint frames. The frame shows
//! what the policy sees, by the same visibility function (`World::visible`): objects out of view
//! are not drawn (an object in a cabinet appears while the wrist camera looks into it), the cue
//! card only while it is on the table (a coloured square for a colour, dots for a count). Frames are for VLM queries and traces.

use hymes_so101::frame_positions;
use nalgebra::Vector3;
use thiserror::Error;
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Stroke, Transform};

use crate::{
    arena::Arena,
    catalog::{Item, Kind},
    setup::Cue,
};

/// Width and height of a frame, pixels.
pub const FRAME_SIZE: u32 = 224;
const SCALE_PX_PER_M: f32 = 520.0;

/// A frame, 8-bit RGB, row-major, no padding.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    /// `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

/// Why a frame could not be encoded.
#[derive(Debug, Error)]
pub enum RenderError {
    #[error("PNG encoding failed: {0}")]
    Png(String),
}

fn project(p: &Vector3<f64>) -> (f32, f32) {
    let (x, y, z) = (p.x as f32, p.y as f32, p.z as f32);
    let u = FRAME_SIZE as f32 / 2.0 - y * SCALE_PX_PER_M;
    let v = FRAME_SIZE as f32 - 14.0 - x * SCALE_PX_PER_M * 0.62 - z * SCALE_PX_PER_M * 0.8;
    (u, v)
}

fn paint(rgb: [u8; 3]) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(rgb[0], rgb[1], rgb[2], 255);
    p.anti_alias = true;
    p
}

fn polygon(pixmap: &mut Pixmap, points: &[Vector3<f64>], rgb: [u8; 3]) {
    let mut pb = PathBuilder::new();
    for (k, p) in points.iter().enumerate() {
        let (u, v) = project(p);
        if k == 0 {
            pb.move_to(u, v)
        } else {
            pb.line_to(u, v)
        }
    }
    pb.close();
    if let Some(path) = pb.finish() {
        pixmap.fill_path(
            &path,
            &paint(rgb),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
}

fn disc(pixmap: &mut Pixmap, centre: &Vector3<f64>, radius_px: f32, rgb: [u8; 3]) {
    let (u, v) = project(centre);
    if let Some(path) = PathBuilder::from_circle(u, v, radius_px) {
        pixmap.fill_path(
            &path,
            &paint(rgb),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }
}

fn shade(rgb: [u8; 3], f: f32) -> [u8; 3] {
    rgb.map(|c| (f32::from(c) * f).clamp(0.0, 255.0) as u8)
}

fn footprint(c: Vector3<f64>, h: [f64; 2], z: f64) -> [Vector3<f64>; 4] {
    [
        Vector3::new(c.x - h[0], c.y - h[1], z),
        Vector3::new(c.x - h[0], c.y + h[1], z),
        Vector3::new(c.x + h[0], c.y + h[1], z),
        Vector3::new(c.x + h[0], c.y - h[1], z),
    ]
}

impl Arena {
    /// Draw the current scene.
    pub fn render(&self) -> RgbImage {
        let w = self.world();
        let Some(mut pixmap) = Pixmap::new(FRAME_SIZE, FRAME_SIZE) else {
            return RgbImage {
                width: 0,
                height: 0,
                rgb: Vec::new(),
            };
        };
        pixmap.fill(Color::from_rgba8(186, 170, 150, 255));
        // far items first
        let mut items: Vec<Item> = Item::ALL
            .into_iter()
            .filter(|i| w.present[i.slot()])
            .collect();
        items.sort_by(|a, b| w.pos[b.slot()].x.total_cmp(&w.pos[a.slot()].x));
        for item in items.iter().copied().filter(|i| !i.is_object()) {
            let c = w.pos[item.slot()];
            match w.kind(item) {
                Kind::Container {
                    half_extent_m,
                    rim_m,
                    ..
                } => {
                    let [a, b, _, _] = footprint(c, half_extent_m, 0.0);
                    let [ta, tb, tc, td] = footprint(c, half_extent_m, rim_m);
                    polygon(&mut pixmap, &[ta, tb, tc, td], shade(item.colour(), 1.1));
                    polygon(&mut pixmap, &[a, b, tb, ta], item.colour());
                }
                Kind::Handle { axis, .. } => {
                    // the door (or drawer front): a panel behind its handle, moving with it
                    let panel = c - Vector3::from(axis) * 0.045;
                    polygon(
                        &mut pixmap,
                        &footprint(panel, [0.045, 0.045], c.z + 0.002),
                        item.colour(),
                    );
                    disc(&mut pixmap, &c, 3.0, [200, 200, 200]);
                }
                Kind::Button { radius_m, .. } => disc(
                    &mut pixmap,
                    &c,
                    radius_m as f32 * SCALE_PX_PER_M,
                    item.colour(),
                ),
                Kind::Marker if item == Item::CueCard => {
                    if let Some(cue) = self.cue() {
                        let card = footprint(c, [0.025, 0.035], 0.001);
                        polygon(&mut pixmap, &card, item.colour());
                        match cue {
                            Cue::Colour(block) => polygon(
                                &mut pixmap,
                                &footprint(c, [0.012, 0.012], 0.002),
                                block.colour(),
                            ),
                            Cue::Count(n) => {
                                for k in 0..n {
                                    let dot =
                                        c + Vector3::new(0.0, 0.025 - 0.0125 * f64::from(k), 0.002);
                                    disc(&mut pixmap, &dot, 2.5, [20, 20, 20]);
                                }
                            }
                        }
                    }
                }
                Kind::Marker => polygon(
                    &mut pixmap,
                    &footprint(c, [0.022, 0.022], 0.0005),
                    item.colour(),
                ),
                Kind::Object { .. } => {}
            }
        }
        for item in items
            .iter()
            .copied()
            .filter(|i| i.is_object() && w.visible(*i))
        {
            let Kind::Object { half_height_m, .. } = w.kind(item) else {
                continue;
            };
            let p = w.pos[item.slot()];
            disc(
                &mut pixmap,
                &(p - Vector3::new(0.0, 0.0, half_height_m * 0.5)),
                9.0,
                shade(item.colour(), 0.8),
            );
            disc(&mut pixmap, &p, 9.0, item.colour());
        }
        self.draw_arm(&mut pixmap);
        let rgb = pixmap
            .pixels()
            .iter()
            .flat_map(|p| [p.red(), p.green(), p.blue()])
            .collect();
        RgbImage {
            width: FRAME_SIZE,
            height: FRAME_SIZE,
            rgb,
        }
    }

    fn draw_arm(&self, pixmap: &mut Pixmap) {
        let q = self.joints();
        let frames = frame_positions(&[q[0], q[1], q[2], q[3], q[4]]);
        let mut pb = PathBuilder::new();
        pb.move_to(project(&Vector3::zeros()).0, project(&Vector3::zeros()).1);
        for f in frames.iter() {
            let (u, v) = project(&f.coords);
            pb.line_to(u, v);
        }
        if let Some(path) = pb.finish() {
            let stroke = Stroke {
                width: 7.0,
                ..Stroke::default()
            };
            pixmap.stroke_path(
                &path,
                &paint([245, 245, 245]),
                &stroke,
                Transform::identity(),
                None,
            );
            let thin = Stroke {
                width: 2.0,
                ..Stroke::default()
            };
            pixmap.stroke_path(
                &path,
                &paint([40, 40, 40]),
                &thin,
                Transform::identity(),
                None,
            );
        }
        let tcp = frames[frames.len() - 1].coords;
        let jaw = 3.0 + 6.0 * self.world().opening as f32;
        disc(pixmap, &tcp, jaw, [255, 140, 0]);
    }
}

impl RgbImage {
    /// The frame as a PNG file's bytes (for a VLM's `data:image/png;base64,` URL or a trace).
    pub fn to_png(&self) -> Result<Vec<u8>, RenderError> {
        let mut pixmap = Pixmap::new(self.width, self.height)
            .ok_or_else(|| RenderError::Png(format!("bad size {}x{}", self.width, self.height)))?;
        for (px, rgb) in pixmap.pixels_mut().iter_mut().zip(self.rgb.chunks_exact(3)) {
            *px = tiny_skia::ColorU8::from_rgba(rgb[0], rgb[1], rgb[2], 255).premultiply();
        }
        pixmap
            .encode_png()
            .map_err(|e| RenderError::Png(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use crate::{Arena, Task};

    #[test]
    fn frames_have_the_size_and_change_when_the_cue_goes() {
        let task = Task::by_id("real-observe-pick").expect("registered");
        let mut arena = Arena::new(&task, 0);
        let first = arena.render();
        assert_eq!(first.rgb.len(), 224 * 224 * 3);
        let hold = arena.joints();
        for _ in 0..20 {
            arena.step(&hold);
        }
        let later = arena.render();
        assert_ne!(first, later, "the cue card left the table");
        let png = later.to_png().expect("encodes");
        assert_eq!(&png[1..4], b"PNG");
    }
}
