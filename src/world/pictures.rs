//! Pictures for people: a rendered scene, a contact sheet of an episode's frames, and the
//! waypoint overlay of the paper's Fig. B2 (K future end-effector waypoints as dots joined by
//! a polyline, ground truth red, prediction blue) drawn on any `RgbImage`.
//!
//! Waypoints are in normalised image coordinates (u / width, v / height), as the geometric
//! path and the h_2D head produce them; pixel = normalised · size. Drawing is integer
//! arithmetic on a fixed sample count: the same inputs give the same bytes.

use super::arm::ArmKinematics;
use super::error::WorldError;
use super::render::{RenderStyle, Renderer, camera_at_resolution};
use super::scene_primitives::state_primitives;
use super::tabletop::TabletopState;
use crate::camera::{Camera, normalized_to_pixel};
use crate::episode::Episode;
use crate::image::RgbImage;

/// Ground-truth colour of Fig. B2.
pub const TRUTH_RED: [u8; 3] = [220, 30, 30];
/// Prediction colour of Fig. B2.
pub const PREDICTION_BLUE: [u8; 3] = [30, 90, 235];

/// The tabletop state rendered at `width`×`height` through `camera`.
pub fn scene_image(
    arm: &dyn ArmKinematics,
    state: &TabletopState,
    camera: &Camera,
    width: u32,
    height: u32,
) -> RgbImage {
    let mut primitives = Vec::new();
    let mut visuals = Vec::new();
    state_primitives(arm, state, &mut visuals, &mut primitives);
    Renderer::new().render(
        &camera_at_resolution(camera, width, height),
        &primitives,
        &RenderStyle::default(),
    )
}

/// Frames tiled row by row, `columns` per row, `gap_px` of `background` between and around.
pub fn contact_sheet(
    frames: &[&RgbImage],
    columns: usize,
    gap_px: u32,
    background: [u8; 3],
) -> Result<RgbImage, WorldError> {
    let Some(first) = frames.first() else {
        return Err(WorldError::Shape {
            what: "contact sheet".to_string(),
            message: "no frames given".to_string(),
        });
    };
    if columns == 0 {
        return Err(WorldError::InvalidParameter {
            name: "contact_sheet.columns".to_string(),
            value: "0".to_string(),
            expected: "at least 1".to_string(),
        });
    }
    let (w, h) = (first.width, first.height);
    if let Some(odd) = frames.iter().position(|f| f.width != w || f.height != h) {
        return Err(WorldError::Shape {
            what: "contact sheet".to_string(),
            message: format!(
                "frame {odd} is {}x{} but frame 0 is {w}x{h}; all frames must share a size",
                frames[odd].width, frames[odd].height
            ),
        });
    }
    let columns = columns.min(frames.len());
    let rows = frames.len().div_ceil(columns);
    let sheet_w = columns as u32 * (w + gap_px) + gap_px;
    let sheet_h = rows as u32 * (h + gap_px) + gap_px;
    let mut sheet = RgbImage::filled(sheet_w, sheet_h, background);
    for (index, frame) in frames.iter().enumerate() {
        let x0 = gap_px + (index % columns) as u32 * (w + gap_px);
        let y0 = gap_px + (index / columns) as u32 * (h + gap_px);
        for y in 0..h {
            let source = (y * w * 3) as usize;
            let target = (((y0 + y) * sheet_w + x0) * 3) as usize;
            sheet.data[target..target + (w * 3) as usize]
                .copy_from_slice(&frame.data[source..source + (w * 3) as usize]);
        }
    }
    Ok(sheet)
}

/// `count` equally spaced frames of an episode (first and last included) as a sheet.
pub fn episode_contact_sheet(
    episode: &Episode,
    count: usize,
    columns: usize,
) -> Result<RgbImage, WorldError> {
    let n = episode.steps.len();
    if n == 0 || count == 0 {
        return Err(WorldError::Shape {
            what: format!("episode {}", episode.meta.episode_id),
            message: "no steps to show (or count = 0)".to_string(),
        });
    }
    let picks: Vec<&RgbImage> = (0..count.min(n))
        .map(|k| {
            let index = if count.min(n) == 1 {
                0
            } else {
                k * (n - 1) / (count.min(n) - 1)
            };
            &episode.steps[index].image
        })
        .collect();
    contact_sheet(&picks, columns, 2, [255, 255, 255])
}

fn plot(image: &mut RgbImage, x: i64, y: i64, colour: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < image.width && (y as u32) < image.height {
        image.set(x as u32, y as u32, colour);
    }
}

fn disc(image: &mut RgbImage, centre: (f64, f64), radius: i64, colour: [u8; 3]) {
    let (cx, cy) = (centre.0.round() as i64, centre.1.round() as i64);
    for dy in -radius..=radius {
        for dx in -radius..=radius {
            if dx * dx + dy * dy <= radius * radius {
                plot(image, cx + dx, cy + dy, colour);
            }
        }
    }
}

/// A line of the given half thickness: samples every half pixel along the segment.
fn line(image: &mut RgbImage, a: (f64, f64), b: (f64, f64), half_thickness: i64, colour: [u8; 3]) {
    let length = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    let samples = (length * 2.0).ceil().max(1.0) as usize;
    for s in 0..=samples {
        let t = s as f64 / samples as f64;
        disc(
            image,
            (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t),
            half_thickness,
            colour,
        );
    }
}

/// Draws one waypoint sequence (normalized image coordinates, `camera::projection`) as a
/// polyline with a dot per point.
pub fn draw_waypoint_path(image: &mut RgbImage, waypoints: &[[f64; 2]], colour: [u8; 3]) {
    let size = image.width.min(image.height) as i64;
    let dot = (size / 90).max(1);
    let thickness = (size / 320).max(0);
    let pixels: Vec<(f64, f64)> = waypoints
        .iter()
        .filter(|p| p[0].is_finite() && p[1].is_finite())
        .map(|&p| {
            let [u, v] = normalized_to_pixel(p, image.width, image.height);
            (u, v)
        })
        .collect();
    for pair in pixels.windows(2) {
        line(image, pair[0], pair[1], thickness, colour);
    }
    for &p in &pixels {
        disc(image, p, dot, colour);
    }
}

/// Fig. B2's overlay: ground truth in red, prediction in blue on top.
pub fn draw_waypoint_overlay(image: &mut RgbImage, truth: &[[f64; 2]], prediction: &[[f64; 2]]) {
    draw_waypoint_path(image, truth, TRUTH_RED);
    draw_waypoint_path(image, prediction, PREDICTION_BLUE);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlay_puts_red_and_blue_dots_where_the_waypoints_are() {
        let mut image = RgbImage::filled(640, 480, [0, 0, 0]);
        let truth = [[0.25, 0.5], [0.5, 0.5]];
        let prediction = [[0.25, 0.25], [0.5, 0.25]];
        draw_waypoint_overlay(&mut image, &truth, &prediction);
        assert_eq!(image.get(160, 240), TRUTH_RED);
        assert_eq!(image.get(240, 240), TRUTH_RED); // on the polyline
        assert_eq!(image.get(320, 120), PREDICTION_BLUE);
        assert_eq!(image.get(240, 360), [0, 0, 0]);
    }

    #[test]
    fn contact_sheet_tiles_frames_and_rejects_mixed_sizes() {
        let a = RgbImage::filled(4, 3, [255, 0, 0]);
        let b = RgbImage::filled(4, 3, [0, 255, 0]);
        let c = RgbImage::filled(4, 3, [0, 0, 255]);
        let sheet = contact_sheet(&[&a, &b, &c], 2, 1, [9, 9, 9]).unwrap();
        assert_eq!((sheet.width, sheet.height), (11, 9));
        assert_eq!(sheet.get(1, 1), [255, 0, 0]);
        assert_eq!(sheet.get(6, 1), [0, 255, 0]);
        assert_eq!(sheet.get(1, 5), [0, 0, 255]);
        assert_eq!(sheet.get(6, 5), [9, 9, 9]);
        let odd = RgbImage::filled(2, 2, [0, 0, 0]);
        let error = contact_sheet(&[&a, &odd], 2, 1, [0, 0, 0]).unwrap_err();
        assert!(error.to_string().contains("frame 1 is 2x2"), "{error}");
    }
}

#[cfg(test)]
mod scene_tests {
    use super::*;
    use crate::world::arm::ArmKinematics;
    use crate::world::evaluate::{EvalParams, initial_states};
    use crate::world::scene::default_camera;
    use crate::world::tabletop::Tabletop;
    use crate::world::task::Task;
    use crate::world::urdf_arm::UrdfArm;
    use std::sync::Arc;

    #[test]
    fn scene_png_is_byte_identical_and_shows_object_target_and_robot() {
        let arm: Arc<dyn ArmKinematics> = Arc::new(UrdfArm::fr3().unwrap());
        let params = EvalParams {
            trials: 1,
            ..EvalParams::default()
        };
        for task in Task::ALL {
            let (_, initial) = initial_states(arm.as_ref(), task, &params)
                .unwrap()
                .remove(0);
            let world = Tabletop::new(arm.clone(), params.controller.clone(), &initial).unwrap();
            let a = scene_image(
                arm.as_ref(),
                &world.state,
                &default_camera().unwrap(),
                320,
                240,
            );
            let b = scene_image(
                arm.as_ref(),
                &world.state,
                &default_camera().unwrap(),
                320,
                240,
            );
            assert_eq!(a.to_png().unwrap(), b.to_png().unwrap());
            // Each surface shows in its own (shaded) colour: count pixels whose hue matches.
            let count = |colour: [u8; 3]| {
                a.data
                    .chunks_exact(3)
                    .filter(|p| {
                        let scale = |c: u8, k: usize| c as f64 / (colour[k] as f64).max(1.0);
                        let r = scale(p[0], 0);
                        (0..3).all(|k| (scale(p[k], k) - r).abs() < 0.08) && r > 0.3
                    })
                    .count()
            };
            assert!(
                count(task.object().colour) > 10,
                "{task}: object not visible"
            );
            assert!(
                count(task.target().colour) > 10,
                "{task}: target not visible"
            );
            assert!(
                count(crate::world::scene_primitives::HAND_COLOUR) > 10,
                "{task}: hand not visible"
            );
        }
    }
}
