//! Heat maps (the sweeps' phase diagrams): a grid of labelled rows × columns, each cell filled
//! by its value on a colour scale and written with its text (the table's cell, e.g.
//! `0.244 ± 0.031`), with a colour bar, laid out as the same drawing primitives as the bar
//! charts ([`super::figure::Layout`]: SVG and PNG carry the same words).
//!
//! Two scales: sequential (viridis, Smith & van der Walt 2015, for rates and errors) from the
//! lowest to the highest value, and diverging (ColorBrewer's RdBu, for signed differences)
//! symmetric about 0, so that white is "no difference". The colours are sampled at nine
//! (viridis) or five (RdBu) anchors and interpolated linearly.

use super::figure::{
    Anchor, BACKGROUND, FigureError, INK, Layout, Shape, tick_decimals, tick_step, title_lines,
    vertical_label,
};
use super::raster_text::text_width;

/// A heat map's data.
#[derive(Clone, Debug, PartialEq)]
pub struct HeatMap {
    pub title: String,
    /// Under the column labels.
    pub x_label: String,
    /// Beside the row labels, read bottom to top.
    pub y_label: String,
    /// Beside the colour bar.
    pub value_label: String,
    pub columns: Vec<String>,
    pub rows: Vec<HeatRow>,
    pub scale: ColourScale,
    /// The colour scale's ends; the values' (diverging: ± the largest magnitude) when absent.
    pub range: Option<(f64, f64)>,
}

/// A row: its label and one cell per column.
#[derive(Clone, Debug, PartialEq)]
pub struct HeatRow {
    pub label: String,
    pub cells: Vec<HeatCell>,
}

/// A cell: the value its colour shows (`None`: missing, drawn grey) and the text written on it.
#[derive(Clone, Debug, PartialEq)]
pub struct HeatCell {
    pub value: Option<f64>,
    pub text: String,
}

/// How values map to colours.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColourScale {
    Sequential,
    Diverging,
}

const VIRIDIS: [[u8; 3]; 9] = [
    [68, 1, 84],
    [72, 40, 120],
    [62, 73, 137],
    [49, 104, 142],
    [38, 130, 142],
    [31, 158, 137],
    [53, 183, 121],
    [110, 206, 88],
    [253, 231, 37],
];

const RDBU: [[u8; 3]; 5] = [
    [202, 0, 32],
    [244, 165, 130],
    [247, 247, 247],
    [146, 197, 222],
    [5, 113, 176],
];

const MISSING_FILL: [u8; 3] = [225, 225, 225];
const CELL_HEIGHT: f64 = 26.0;
const MIN_CELL_WIDTH: f64 = 84.0;
const BAR_WIDTH: f64 = 16.0;
const BAR_STRIPS: usize = 64;

/// The colour at `t` ∈ [0, 1] of a palette sampled at equal steps.
fn sample(palette: &[[u8; 3]], t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0) * (palette.len() - 1) as f64;
    let i = (t.floor() as usize).min(palette.len() - 2);
    let f = t - i as f64;
    let mix = |a: u8, b: u8| (f64::from(a) + (f64::from(b) - f64::from(a)) * f).round() as u8;
    let (a, b) = (palette[i], palette[i + 1]);
    [mix(a[0], b[0]), mix(a[1], b[1]), mix(a[2], b[2])]
}

impl ColourScale {
    fn colour(self, t: f64) -> [u8; 3] {
        match self {
            ColourScale::Sequential => sample(&VIRIDIS, t),
            ColourScale::Diverging => sample(&RDBU, t),
        }
    }
}

/// Black on light fills, white on dark ones (Rec. 709 luma).
fn text_colour(fill: [u8; 3]) -> [u8; 3] {
    let luma =
        0.2126 * f64::from(fill[0]) + 0.7152 * f64::from(fill[1]) + 0.0722 * f64::from(fill[2]);
    if luma < 128.0 { BACKGROUND } else { INK }
}

impl HeatMap {
    fn check(&self) -> Result<(), FigureError> {
        if self.rows.is_empty() || self.columns.is_empty() {
            return Err(FigureError(
                "a heat map needs at least one row and one column".into(),
            ));
        }
        for row in &self.rows {
            if row.cells.len() != self.columns.len() {
                return Err(FigureError(format!(
                    "row `{}`: {} cells for {} columns",
                    row.label,
                    row.cells.len(),
                    self.columns.len()
                )));
            }
            if let Some(value) = row
                .cells
                .iter()
                .filter_map(|c| c.value)
                .find(|v| !v.is_finite())
            {
                return Err(FigureError(format!(
                    "row `{}`: a cell's value is not a finite number ({value})",
                    row.label
                )));
            }
        }
        if let Some((low, high)) = self.range
            && !(low.is_finite() && high.is_finite() && low < high)
        {
            return Err(FigureError(format!(
                "the colour range [{low}, {high}] is not an interval"
            )));
        }
        Ok(())
    }

    /// The colour scale's ends.
    fn ends(&self) -> (f64, f64) {
        if let Some(range) = self.range {
            return range;
        }
        let values = || {
            self.rows
                .iter()
                .flat_map(|r| r.cells.iter().filter_map(|c| c.value))
        };
        match self.scale {
            ColourScale::Diverging => {
                let limit = values().fold(0.0f64, |m, v| m.max(v.abs()));
                if limit > 0.0 {
                    (-limit, limit)
                } else {
                    (-1.0, 1.0)
                }
            }
            ColourScale::Sequential => {
                let low = values().fold(f64::INFINITY, f64::min);
                let high = values().fold(f64::NEG_INFINITY, f64::max);
                if low.is_finite() && high > low {
                    (low, high)
                } else if low.is_finite() {
                    (low - 0.5, low + 0.5)
                } else {
                    (0.0, 1.0)
                }
            }
        }
    }

    /// Lays the heat map out.
    pub fn layout(&self) -> Result<Layout, FigureError> {
        self.check()?;
        let (geometry, mut shapes) = self.geometry();
        self.push_cells(&geometry, &mut shapes);
        self.push_axis_labels(&geometry, &mut shapes);
        self.push_colour_bar(&geometry, &mut shapes);
        Ok(Layout {
            width_px: geometry.width.ceil() as u32,
            height_px: geometry.height.ceil() as u32,
            shapes,
        })
    }

    /// Where the parts go: cells wide enough for every cell text and column label, row labels
    /// on the left, the colour bar on the right, the title above (its lines, the shapes
    /// returned with the geometry).
    fn geometry(&self) -> (HeatGeometry, Vec<Shape>) {
        let (low, high) = self.ends();
        let texts = self
            .rows
            .iter()
            .flat_map(|r| r.cells.iter().map(|c| c.text.as_str()));
        let cell_width = texts
            .chain(self.columns.iter().map(String::as_str))
            .map(|t| text_width(t, 10.0) + 12.0)
            .fold(MIN_CELL_WIDTH, f64::max);
        let label_width = self
            .rows
            .iter()
            .map(|r| text_width(&r.label, 11.0))
            .fold(0.0, f64::max);
        let plot_left = (32.0 + label_width + 10.0).round();
        let plot_right = plot_left + cell_width * self.columns.len() as f64;
        let step = tick_step(high - low, 4.0);
        let decimals = tick_decimals(step);
        let ticks = (low / step).ceil() as i64..=(high / step).floor() as i64;
        let tick_width = ticks
            .clone()
            .map(|i| text_width(&format!("{:.decimals$}", step * i as f64), 11.0))
            .fold(0.0, f64::max);
        let bar_left = plot_right + 24.0;
        let width = bar_left + BAR_WIDTH + 6.0 + tick_width + 30.0;
        let title = title_lines(&self.title, width, 26.0);
        let plot_top = 14.0 + 18.0 * title.len() as f64 + 10.0;
        let plot_bottom = plot_top + CELL_HEIGHT * self.rows.len() as f64;
        let geometry = HeatGeometry {
            low,
            high,
            cell_width,
            plot_left,
            plot_right,
            plot_top,
            plot_bottom,
            bar_left,
            width,
            height: plot_bottom + 50.0,
            step,
            decimals,
            ticks,
            tick_width,
        };
        (geometry, title)
    }

    /// Each row's label, then its cells: filled by value (grey where missing), their text
    /// black or white by the fill.
    fn push_cells(&self, geometry: &HeatGeometry, shapes: &mut Vec<Shape>) {
        let HeatGeometry {
            cell_width,
            plot_left,
            plot_top,
            ..
        } = *geometry;
        for (r, row) in self.rows.iter().enumerate() {
            let top = plot_top + CELL_HEIGHT * r as f64;
            shapes.push(Shape::text(
                plot_left - 8.0,
                top + CELL_HEIGHT / 2.0 + 4.0,
                &row.label,
                11.0,
                Anchor::End,
            ));
            for (c, cell) in row.cells.iter().enumerate() {
                let left = plot_left + cell_width * c as f64;
                let fill = cell
                    .value
                    .map_or(MISSING_FILL, |v| self.scale.colour(geometry.position(v)));
                shapes.push(Shape::Rect {
                    x: left,
                    y: top,
                    width: cell_width,
                    height: CELL_HEIGHT,
                    rgb: fill,
                });
                shapes.push(Shape::Text {
                    x: left + cell_width / 2.0,
                    y: top + CELL_HEIGHT / 2.0 + 4.0,
                    text: cell.text.clone(),
                    size: 10.0,
                    anchor: Anchor::Middle,
                    vertical: false,
                    rgb: text_colour(fill),
                });
            }
        }
    }

    /// The column labels and the x label under the grid, the y label beside the row labels.
    fn push_axis_labels(&self, geometry: &HeatGeometry, shapes: &mut Vec<Shape>) {
        let HeatGeometry {
            cell_width,
            plot_left,
            plot_right,
            plot_top,
            plot_bottom,
            ..
        } = *geometry;
        for (c, label) in self.columns.iter().enumerate() {
            let centre = plot_left + cell_width * (c as f64 + 0.5);
            shapes.push(Shape::text(
                centre,
                plot_bottom + 16.0,
                label,
                11.0,
                Anchor::Middle,
            ));
        }
        shapes.push(Shape::text(
            (plot_left + plot_right) / 2.0,
            plot_bottom + 38.0,
            &self.x_label,
            12.0,
            Anchor::Middle,
        ));
        shapes.push(vertical_label(
            16.0,
            (plot_top + plot_bottom) / 2.0,
            &self.y_label,
        ));
    }

    /// The colour bar, high values on top, with its ticks and label.
    fn push_colour_bar(&self, geometry: &HeatGeometry, shapes: &mut Vec<Shape>) {
        let HeatGeometry {
            plot_top,
            plot_bottom,
            bar_left,
            step,
            decimals,
            tick_width,
            ..
        } = *geometry;
        let strip = (plot_bottom - plot_top) / BAR_STRIPS as f64;
        for i in 0..BAR_STRIPS {
            let t = 1.0 - (i as f64 + 0.5) / BAR_STRIPS as f64;
            shapes.push(Shape::Rect {
                x: bar_left,
                y: plot_top + strip * i as f64,
                width: BAR_WIDTH,
                height: strip,
                rgb: self.scale.colour(t),
            });
        }
        for i in geometry.ticks.clone() {
            let v = step * i as f64;
            let y = plot_bottom - geometry.position(v) * (plot_bottom - plot_top);
            shapes.push(Shape::Line {
                x1: bar_left + BAR_WIDTH,
                y1: y,
                x2: bar_left + BAR_WIDTH + 4.0,
                y2: y,
                rgb: INK,
            });
            shapes.push(Shape::text(
                bar_left + BAR_WIDTH + 6.0,
                y + 4.0,
                format!("{v:.decimals$}"),
                11.0,
                Anchor::Start,
            ));
        }
        shapes.push(vertical_label(
            bar_left + BAR_WIDTH + 6.0 + tick_width + 20.0,
            (plot_top + plot_bottom) / 2.0,
            &self.value_label,
        ));
    }
}

/// Where a heat map's parts go (pixels), and its colour scale's ends and ticks.
struct HeatGeometry {
    /// The colour scale's ends.
    low: f64,
    high: f64,
    cell_width: f64,
    plot_left: f64,
    plot_right: f64,
    plot_top: f64,
    plot_bottom: f64,
    /// The colour bar's left edge.
    bar_left: f64,
    width: f64,
    height: f64,
    /// The colour bar's ticks: the multiples `ticks` of `step`, written with `decimals`, the
    /// widest `tick_width` pixels wide.
    step: f64,
    decimals: usize,
    ticks: std::ops::RangeInclusive<i64>,
    tick_width: f64,
}

impl HeatGeometry {
    /// Where `v` lies on the colour scale, in [0, 1].
    fn position(&self, v: f64) -> f64 {
        ((v - self.low) / (self.high - self.low)).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn heat_map(scale: ColourScale) -> HeatMap {
        let cell = |v: f64| HeatCell {
            value: Some(v),
            text: format!("{v:.2}"),
        };
        HeatMap {
            title: "Preservation gap against spatial and control error (simulated world)".into(),
            x_label: "spatial error".into(),
            y_label: "control error".into(),
            value_label: "gap (σ)".into(),
            columns: vec!["0 mm".into(), "8 mm".into()],
            rows: vec![
                HeatRow {
                    label: "0 frames".into(),
                    cells: vec![cell(-0.5), cell(0.25)],
                },
                HeatRow {
                    label: "3 frames".into(),
                    cells: vec![
                        cell(1.0),
                        HeatCell {
                            value: None,
                            text: "—".into(),
                        },
                    ],
                },
            ],
            scale,
            range: None,
        }
    }

    fn rects(layout: &Layout) -> Vec<[u8; 3]> {
        layout
            .shapes
            .iter()
            .filter_map(|s| match s {
                Shape::Rect { rgb, width, .. } if *width > BAR_WIDTH => Some(*rgb),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn palettes_run_from_their_first_to_their_last_anchor() {
        assert_eq!(sample(&VIRIDIS, 0.0), VIRIDIS[0]);
        assert_eq!(sample(&VIRIDIS, 1.0), VIRIDIS[8]);
        assert_eq!(sample(&RDBU, 0.5), RDBU[2]);
        assert_eq!(sample(&RDBU, -3.0), RDBU[0]);
        assert_eq!(text_colour(VIRIDIS[0]), BACKGROUND);
        assert_eq!(text_colour(VIRIDIS[8]), INK);
    }

    #[test]
    fn cells_take_their_colour_from_the_scale_and_missing_cells_are_grey() {
        let sequential = heat_map(ColourScale::Sequential).layout().unwrap();
        // Lowest value (−0.5) at the palette's start, highest (1.0) at its end.
        assert_eq!(
            rects(&sequential),
            vec![VIRIDIS[0], sample(&VIRIDIS, 0.5), VIRIDIS[8], MISSING_FILL]
        );
        let diverging = heat_map(ColourScale::Diverging).layout().unwrap();
        // Symmetric about 0: −0.5 of a ±1 scale is a quarter of the way.
        assert_eq!(rects(&diverging)[0], sample(&RDBU, 0.25));
        assert_eq!(rects(&diverging)[2], RDBU[4]);
    }

    #[test]
    fn the_png_carries_the_words_and_both_renderings_are_deterministic() {
        let layout = heat_map(ColourScale::Sequential).layout().unwrap();
        let svg = layout.svg();
        assert!(svg.contains(">gap (σ)</text>") && svg.contains(">0 frames</text>"));
        // The dark cell's text is white.
        assert!(svg.contains("fill=\"#ffffff\">-0.50</text>"), "{svg}");
        assert_eq!(
            svg,
            heat_map(ColourScale::Sequential).layout().unwrap().svg()
        );
        let image = layout.raster();
        // The row label's pixels: some ink left of the grid, on the first row's baseline.
        let label_row = layout
            .shapes
            .iter()
            .find_map(|s| match s {
                Shape::Text { text, y, .. } if text == "0 frames" => Some(*y as u32),
                _ => None,
            })
            .unwrap();
        let inked = (0..image.width / 3)
            .flat_map(|x| (label_row - 6..label_row + 4).map(move |y| (x, y)))
            .filter(|&(x, y)| image.get(x, y) == INK)
            .count();
        assert!(inked > 10, "{inked} pixels of the row label");
        assert_eq!(image.to_png().unwrap(), layout.raster().to_png().unwrap());
    }

    #[test]
    fn bad_grids_are_errors() {
        let mut map = heat_map(ColourScale::Sequential);
        map.rows[0].cells.pop();
        assert!(
            map.layout()
                .unwrap_err()
                .0
                .contains("1 cells for 2 columns")
        );
        let mut map = heat_map(ColourScale::Sequential);
        map.rows[0].cells[0].value = Some(f64::NAN);
        assert!(map.layout().unwrap_err().0.contains("not a finite number"));
        let mut map = heat_map(ColourScale::Sequential);
        map.range = Some((1.0, 1.0));
        assert!(map.layout().unwrap_err().0.contains("not an interval"));
    }
}
