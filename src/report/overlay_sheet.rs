//! Fig. B2's contact sheet: held-out frames with their K future waypoints drawn on them,
//! ground truth red and prediction blue (`world::pictures::draw_waypoint_overlay`), one
//! episode per row and one time step per column. Frames are enlarged by a whole factor
//! (nearest neighbour) first, so that dots on a 64-pixel frame stay visible.
//!
//! Waypoints are normalized image coordinates (`camera::projection`'s convention). Plain data
//! in, pixels out; the same panels give the same bytes.

use crate::image::RgbImage;
use crate::world::WorldError;
use crate::world::pictures::{contact_sheet, draw_waypoint_overlay};

/// One panel: a frame, its true and its predicted waypoints.
#[derive(Clone, Debug, PartialEq)]
pub struct OverlayPanel {
    pub frame: RgbImage,
    pub truth: Vec<[f64; 2]>,
    pub prediction: Vec<[f64; 2]>,
}

/// Gap between panels, pixels of the sheet.
pub const GAP_PX: u32 = 4;
const BACKGROUND: [u8; 3] = [255, 255, 255];

/// `count` indices spread evenly over `0..len`, first and last included (all of them when
/// `len <= count`).
pub fn equispaced(len: usize, count: usize) -> Vec<usize> {
    if len <= count {
        return (0..len).collect();
    }
    if count == 1 {
        return vec![0];
    }
    (0..count)
        .map(|i| (i * (len - 1) + (count - 1) / 2) / (count - 1))
        .collect()
}

/// The image enlarged `factor` times, each pixel a `factor`×`factor` block.
pub fn enlarge(image: &RgbImage, factor: u32) -> RgbImage {
    let mut out = RgbImage::filled(image.width * factor, image.height * factor, [0, 0, 0]);
    for y in 0..out.height {
        for x in 0..out.width {
            out.set(x, y, image.get(x / factor, y / factor));
        }
    }
    out
}

/// The sheet: panels row by row, `columns` per row, each frame enlarged by `factor`.
pub fn overlay_sheet(
    panels: &[OverlayPanel],
    columns: usize,
    factor: u32,
) -> Result<RgbImage, WorldError> {
    let drawn: Vec<RgbImage> = panels
        .iter()
        .map(|panel| {
            let mut frame = enlarge(&panel.frame, factor.max(1));
            draw_waypoint_overlay(&mut frame, &panel.truth, &panel.prediction);
            frame
        })
        .collect();
    contact_sheet(
        &drawn.iter().collect::<Vec<_>>(),
        columns,
        GAP_PX,
        BACKGROUND,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::pictures::{PREDICTION_BLUE, TRUTH_RED};

    #[test]
    fn equispaced_takes_the_ends_and_spreads_the_rest() {
        assert_eq!(equispaced(9, 5), vec![0, 2, 4, 6, 8]);
        assert_eq!(equispaced(10, 5), vec![0, 2, 5, 7, 9]);
        assert_eq!(equispaced(3, 5), vec![0, 1, 2]);
        assert_eq!(equispaced(7, 1), vec![0]);
    }

    #[test]
    fn sheet_has_the_grid_size_and_colours_in_place() {
        let frame = RgbImage::filled(16, 12, [0, 0, 0]);
        let panel = OverlayPanel {
            frame,
            truth: vec![[0.25, 0.5], [0.75, 0.5]],
            prediction: vec![[0.25, 0.25], [0.75, 0.25]],
        };
        let sheet = overlay_sheet(&vec![panel; 6], 3, 4).unwrap();
        // 3 × 2 panels of 64 × 48 with 4 px gaps around and between.
        assert_eq!(
            (sheet.width, sheet.height),
            (3 * 64 + 4 * 4, 2 * 48 + 3 * 4)
        );
        // Panel (1, 1): origin (4 + 68, 4 + 52); truth dot at (16, 24), prediction at (16, 12).
        let (x0, y0) = (4 + 68, 4 + 52);
        assert_eq!(sheet.get(x0 + 16, y0 + 24), TRUTH_RED);
        assert_eq!(sheet.get(x0 + 16, y0 + 12), PREDICTION_BLUE);
        assert_eq!(sheet.get(x0 + 2, y0 + 40), [0, 0, 0]);
        assert_eq!(sheet.get(1, 1), BACKGROUND);
    }
}
