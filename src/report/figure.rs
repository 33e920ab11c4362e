//! Bar-chart figures (the preservation-gap figure): panels of grouped bars with optional
//! error whiskers, laid out once as drawing primitives in pixel coordinates ([`Layout`], also
//! what [`super::heat_map`] lays out) and written as SVG or as a PNG raster of the same shapes
//! and words (title, axis ticks, group labels, legend, value labels; the raster's text in
//! bitmap fonts, [`super::raster_text`]).
//!
//! Everything is deterministic: numbers are written with fixed decimals, shapes are snapped
//! to whole pixels in the raster, and nothing depends on the clock, the machine or map order.
//! Plain data in, text or pixels out: this module knows nothing of recipes or stores.

use crate::image::RgbImage;

mod paint;

/// A figure: a title and panels side by side.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    pub title: String,
    pub panels: Vec<BarChart>,
}

/// One panel: groups of bars, one bar per series in each group.
#[derive(Clone, Debug, PartialEq)]
pub struct BarChart {
    pub title: String,
    pub y_label: String,
    pub series: Vec<Series>,
    pub groups: Vec<BarGroup>,
}

/// A series: its legend label and colour.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub label: String,
    pub rgb: [u8; 3],
}

/// A group of bars under one label; `bars[i]` belongs to series `i`.
#[derive(Clone, Debug, PartialEq)]
pub struct BarGroup {
    pub label: String,
    pub bars: Vec<Bar>,
}

/// A bar's height and its whisker: from `low` to `high` in the bar's units (a standard
/// deviation either side, or an asymmetric interval such as Wilson's).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bar {
    pub value: f64,
    pub whisker: Option<(f64, f64)>,
}

impl Bar {
    /// A bar with a whisker of `error` either side.
    pub fn symmetric(value: f64, error: f64) -> Self {
        Self {
            value,
            whisker: Some((value - error, value + error)),
        }
    }

    /// The whisker's ends, or the bar's value for both.
    fn extent(&self) -> (f64, f64) {
        self.whisker.unwrap_or((self.value, self.value))
    }
}

/// Why a figure cannot be drawn.
#[derive(Clone, Debug, PartialEq)]
pub struct FigureError(pub String);

impl std::fmt::Display for FigureError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for FigureError {}

/// Figure size and panel geometry, pixels.
pub const PANEL_WIDTH_PX: u32 = 480;
pub const FIGURE_HEIGHT_PX: u32 = 400;
const TITLE_HEIGHT: f64 = 36.0;
const MARGIN_LEFT: f64 = 64.0;
const MARGIN_RIGHT: f64 = 16.0;
const MARGIN_TOP: f64 = 40.0;
const MARGIN_BOTTOM: f64 = 72.0;
/// Pixels per line of a wrapped title.
const TITLE_LINE_HEIGHT: f64 = 18.0;
pub(super) const BACKGROUND: [u8; 3] = [255, 255, 255];
pub(super) const INK: [u8; 3] = [0, 0, 0];
const GRID: [u8; 3] = [220, 220, 220];

/// A drawing primitive, pixels from the top-left corner.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    Rect {
        x: f64,
        y: f64,
        width: f64,
        height: f64,
        rgb: [u8; 3],
    },
    Line {
        x1: f64,
        y1: f64,
        x2: f64,
        y2: f64,
        rgb: [u8; 3],
    },
    Text {
        x: f64,
        y: f64,
        text: String,
        size: f64,
        anchor: Anchor,
        /// Read bottom to top (turned 90° about its anchor), as a y-axis label.
        vertical: bool,
        rgb: [u8; 3],
    },
}

impl Shape {
    /// A black text.
    pub fn text(x: f64, y: f64, text: impl Into<String>, size: f64, anchor: Anchor) -> Self {
        Shape::Text {
            x,
            y,
            text: text.into(),
            size,
            anchor,
            vertical: false,
            rgb: INK,
        }
    }
}

/// `text` cut at spaces into lines of at most `width` pixels at `size` (a word longer than
/// that stands on its own line).
pub fn wrap(text: &str, width: f64, size: f64) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        let candidate = if line.is_empty() {
            word.to_string()
        } else {
            format!("{line} {word}")
        };
        if !line.is_empty() && super::raster_text::text_width(&candidate, size) > width {
            lines.push(std::mem::replace(&mut line, word.to_string()));
        } else {
            line = candidate;
        }
    }
    if !line.is_empty() || lines.is_empty() {
        lines.push(line);
    }
    lines
}

/// Where a text's `x` is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Anchor {
    Start,
    Middle,
    End,
}

/// The figure as primitives, with its size.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    pub width_px: u32,
    pub height_px: u32,
    pub shapes: Vec<Shape>,
}

/// A "nice" tick step (1, 2 or 5 × 10^k) giving about `target` intervals over `span`.
pub(super) fn tick_step(span: f64, target: f64) -> f64 {
    let raw = span / target;
    let magnitude = 10f64.powf(raw.log10().floor());
    let fraction = raw / magnitude;
    let nice = if fraction <= 1.0 {
        1.0
    } else if fraction <= 2.0 {
        2.0
    } else if fraction <= 5.0 {
        5.0
    } else {
        10.0
    };
    nice * magnitude
}

/// Decimals that show a tick step exactly.
pub(super) fn tick_decimals(step: f64) -> usize {
    (-step.log10().floor()).max(0.0) as usize
}

fn check(figure: &Figure) -> Result<(), FigureError> {
    if figure.panels.is_empty() {
        return Err(FigureError("a figure needs at least one panel".into()));
    }
    for panel in &figure.panels {
        for group in &panel.groups {
            if group.bars.len() != panel.series.len() {
                return Err(FigureError(format!(
                    "panel `{}`, group `{}`: {} bars for {} series",
                    panel.title,
                    group.label,
                    group.bars.len(),
                    panel.series.len()
                )));
            }
            for bar in &group.bars {
                let (low, high) = bar.extent();
                if !bar.value.is_finite() || !low.is_finite() || !high.is_finite() || low > high {
                    return Err(FigureError(format!(
                        "panel `{}`, group `{}`: a bar is not a finite number (value {}, whisker {:?})",
                        panel.title, group.label, bar.value, bar.whisker
                    )));
                }
            }
        }
    }
    Ok(())
}

/// A title centred over a figure `width` pixels wide, wrapped to fit it, its first line's
/// baseline at `first_y`: one text per line.
pub(super) fn title_lines(title: &str, width: f64, first_y: f64) -> Vec<Shape> {
    wrap(title, width - 16.0, 16.0)
        .into_iter()
        .enumerate()
        .map(|(i, line)| {
            let y = first_y + TITLE_LINE_HEIGHT * i as f64;
            Shape::text(width / 2.0, y, line, 16.0, Anchor::Middle)
        })
        .collect()
}

/// Lays the figure out.
pub fn layout(figure: &Figure) -> Result<Layout, FigureError> {
    check(figure)?;
    let width_px = PANEL_WIDTH_PX * figure.panels.len() as u32;
    let mut shapes = title_lines(&figure.title, f64::from(width_px), 24.0);
    // A title of several lines pushes the panels down.
    let drop = TITLE_LINE_HEIGHT * (shapes.len() - 1) as f64;
    for (p, panel) in figure.panels.iter().enumerate() {
        layout_panel(
            panel,
            f64::from(PANEL_WIDTH_PX) * p as f64,
            drop,
            &mut shapes,
        );
    }
    Ok(Layout {
        width_px,
        height_px: FIGURE_HEIGHT_PX + drop as u32,
        shapes,
    })
}

/// A panel's plot area (pixels) and its value axis: `low..high`, ticks every `step`, mapped
/// onto the area's height.
struct PanelAxes {
    left: f64,
    right: f64,
    top: f64,
    bottom: f64,
    low: f64,
    high: f64,
    step: f64,
}

impl PanelAxes {
    /// The plot area of the panel whose left edge is at `left`, `drop` below the figure's top
    /// (a title of several lines), and a value range that holds every bar, its whisker and 0,
    /// widened to whole ticks.
    fn new(panel: &BarChart, left: f64, drop: f64) -> Self {
        let bars = panel.groups.iter().flat_map(|g| g.bars.iter());
        let (mut low, mut high) = (0.0f64, 0.0f64);
        for bar in bars {
            let (bottom, top) = bar.extent();
            low = low.min(bottom.min(bar.value));
            high = high.max(top.max(bar.value));
        }
        if high - low <= 0.0 {
            high = 1.0;
        }
        let step = tick_step(high - low, 5.0);
        PanelAxes {
            left: left + MARGIN_LEFT,
            right: left + f64::from(PANEL_WIDTH_PX) - MARGIN_RIGHT,
            top: drop + TITLE_HEIGHT + MARGIN_TOP,
            bottom: drop + f64::from(FIGURE_HEIGHT_PX) - MARGIN_BOTTOM,
            low: (low / step).floor() * step,
            high: (high / step).ceil() * step,
            step,
        }
    }

    /// The pixel row of the value `v`.
    fn y_of(&self, v: f64) -> f64 {
        self.bottom - (v - self.low) / (self.high - self.low) * (self.bottom - self.top)
    }
}

/// A text read bottom to top, centred on `(x, y)`: a y-axis label.
pub(super) fn vertical_label(x: f64, y: f64, text: &str) -> Shape {
    Shape::Text {
        x,
        y,
        text: text.to_string(),
        size: 11.0,
        anchor: Anchor::Middle,
        vertical: true,
        rgb: INK,
    }
}

/// One panel: its title, grid and ticks, y label, bars with group labels, axes and legend.
fn layout_panel(panel: &BarChart, left: f64, drop: f64, shapes: &mut Vec<Shape>) {
    let axes = PanelAxes::new(panel, left, drop);
    shapes.push(Shape::text(
        (axes.left + axes.right) / 2.0,
        drop + TITLE_HEIGHT + 20.0,
        &panel.title,
        13.0,
        Anchor::Middle,
    ));
    push_grid(&axes, shapes);
    shapes.push(vertical_label(
        left + 16.0,
        (axes.top + axes.bottom) / 2.0,
        &panel.y_label,
    ));
    push_bar_groups(panel, &axes, shapes);
    // Axes.
    let zero = axes.y_of(0.0);
    shapes.push(Shape::Line {
        x1: axes.left,
        y1: zero,
        x2: axes.right,
        y2: zero,
        rgb: INK,
    });
    shapes.push(Shape::Line {
        x1: axes.left,
        y1: axes.top,
        x2: axes.left,
        y2: axes.bottom,
        rgb: INK,
    });
    push_legend(panel, &axes, shapes);
}

/// A grid line and a tick label at every tick of the value axis.
fn push_grid(axes: &PanelAxes, shapes: &mut Vec<Shape>) {
    let decimals = tick_decimals(axes.step);
    let ticks = ((axes.high - axes.low) / axes.step).round() as i64;
    for i in 0..=ticks {
        let v = axes.low + axes.step * i as f64;
        let y = axes.y_of(v);
        shapes.push(Shape::Line {
            x1: axes.left,
            y1: y,
            x2: axes.right,
            y2: y,
            rgb: GRID,
        });
        shapes.push(Shape::text(
            axes.left - 6.0,
            y + 4.0,
            format!("{v:.decimals$}"),
            11.0,
            Anchor::End,
        ));
    }
}

/// Each group's bars side by side, then its label under the plot (a label `a · b` on two
/// lines, so that long labels of narrow groups do not run into each other).
fn push_bar_groups(panel: &BarChart, axes: &PanelAxes, shapes: &mut Vec<Shape>) {
    let groups = panel.groups.len().max(1) as f64;
    let group_width = (axes.right - axes.left) / groups;
    let series = panel.series.len().max(1) as f64;
    let bar_width = group_width * 0.7 / series;
    for (g, group) in panel.groups.iter().enumerate() {
        let group_left = axes.left + group_width * g as f64 + group_width * 0.15;
        for (s, bar) in group.bars.iter().enumerate() {
            let x = group_left + bar_width * s as f64;
            push_bar(bar, (x, bar_width), panel.series[s].rgb, axes, shapes);
        }
        for (line, text) in group.label.split(" · ").enumerate() {
            shapes.push(Shape::text(
                axes.left + group_width * (g as f64 + 0.5),
                axes.bottom + 14.0 + 12.0 * line as f64,
                text,
                10.0,
                Anchor::Middle,
            ));
        }
    }
}

/// A bar from 0 to its value at `x` (`width` wide), its whisker with end caps, and its value
/// written above it (below, for a negative one).
fn push_bar(
    bar: &Bar,
    (x, width): (f64, f64),
    rgb: [u8; 3],
    axes: &PanelAxes,
    shapes: &mut Vec<Shape>,
) {
    let zero = axes.y_of(0.0);
    let y = axes.y_of(bar.value);
    shapes.push(Shape::Rect {
        x,
        y: y.min(zero),
        width,
        height: (zero - y).abs(),
        rgb,
    });
    let centre = x + width / 2.0;
    if let Some((whisker_low, whisker_high)) = bar.whisker {
        let (top, bottom) = (axes.y_of(whisker_high), axes.y_of(whisker_low));
        shapes.push(Shape::Line {
            x1: centre,
            y1: top,
            x2: centre,
            y2: bottom,
            rgb: INK,
        });
        for end in [top, bottom] {
            shapes.push(Shape::Line {
                x1: centre - width / 4.0,
                y1: end,
                x2: centre + width / 4.0,
                y2: end,
                rgb: INK,
            });
        }
    }
    let label_y = if bar.value >= 0.0 {
        axes.y_of(bar.extent().1.max(bar.value)) - 4.0
    } else {
        axes.y_of(bar.extent().0.min(bar.value)) + 12.0
    };
    shapes.push(Shape::text(
        centre,
        label_y,
        format!("{:.2}", bar.value),
        9.0,
        Anchor::Middle,
    ));
}

/// A swatch and a label per series, under the group labels.
fn push_legend(panel: &BarChart, axes: &PanelAxes, shapes: &mut Vec<Shape>) {
    for (s, entry) in panel.series.iter().enumerate() {
        let x = axes.left + 110.0 * s as f64;
        let y = axes.bottom + 42.0;
        shapes.push(Shape::Rect {
            x,
            y,
            width: 12.0,
            height: 12.0,
            rgb: entry.rgb,
        });
        shapes.push(Shape::text(
            x + 16.0,
            y + 10.0,
            &entry.label,
            11.0,
            Anchor::Start,
        ));
    }
}

/// The figure as an SVG document.
pub fn render_svg(figure: &Figure) -> Result<String, FigureError> {
    Ok(layout(figure)?.svg())
}

/// The figure rasterised, text included.
pub fn render_raster(figure: &Figure) -> Result<RgbImage, FigureError> {
    Ok(layout(figure)?.raster())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figure() -> Figure {
        let series = vec![
            Series {
                label: "R→R".into(),
                rgb: [31, 119, 180],
            },
            Series {
                label: "S→R".into(),
                rgb: [255, 127, 14],
            },
        ];
        Figure {
            title: "Preservation gap <simulated>".into(),
            panels: vec![BarChart {
                title: "(a)".into(),
                y_label: "nL1 (σ)".into(),
                series,
                groups: vec![
                    BarGroup {
                        label: "waypoints".into(),
                        bars: vec![
                            Bar::symmetric(0.5, 0.1),
                            Bar {
                                value: 1.0,
                                whisker: None,
                            },
                        ],
                    },
                    BarGroup {
                        label: "Δactions".into(),
                        bars: vec![
                            Bar {
                                value: -0.25,
                                whisker: None,
                            },
                            Bar {
                                value: 0.0,
                                whisker: None,
                            },
                        ],
                    },
                ],
            }],
        }
    }

    #[test]
    fn ticks_are_nice_numbers() {
        assert_eq!(tick_step(1.0, 5.0), 0.2);
        assert_eq!(tick_step(1.38, 5.0), 0.5);
        assert_eq!(tick_decimals(0.2), 1);
        assert_eq!(tick_decimals(5.0), 0);
    }

    #[test]
    fn bars_stand_on_the_zero_line_in_their_colours() {
        let image = render_raster(&figure()).unwrap();
        assert_eq!(
            (image.width, image.height),
            (PANEL_WIDTH_PX, FIGURE_HEIGHT_PX)
        );
        // Axis from -0.4 to 1.2 (step 0.2... ) : find the bars' columns by their layout.
        let layout = layout(&figure()).unwrap();
        let rects: Vec<_> = layout
            .shapes
            .iter()
            .filter_map(|s| match s {
                Shape::Rect {
                    x,
                    y,
                    width,
                    height,
                    rgb,
                } => Some((*x, *y, *width, *height, *rgb)),
                _ => None,
            })
            .collect();
        // Four bars then two legend swatches.
        assert_eq!(rects.len(), 6);
        let (x, y, width, height, rgb) = rects[1];
        assert_eq!(rgb, [255, 127, 14]);
        // The S→R waypoint bar (1.0) is twice as tall as the R→R one (0.5), and a negative bar
        // hangs from the same zero line its positive neighbours stand on.
        assert!((height - 2.0 * rects[0].3).abs() < 1e-9);
        assert!((rects[2].1 - (rects[0].1 + rects[0].3)).abs() < 1e-9);
        let centre = image.get((x + width / 2.0) as u32, (y + height / 2.0) as u32);
        assert_eq!(centre, [255, 127, 14]);
        // The top-left corner is background.
        assert_eq!(image.get(1, 1), BACKGROUND);
    }

    #[test]
    fn svg_has_text_escaped_and_is_deterministic() {
        let svg = render_svg(&figure()).unwrap();
        assert!(svg.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"480\""));
        assert!(svg.contains(">Preservation gap &lt;simulated&gt;</text>"));
        assert!(svg.contains(">Δactions</text>"));
        assert!(
            svg.contains("transform=\"rotate(-90 16.00 "),
            "the y label is turned"
        );
        assert!(svg.contains(">0.50</text>") && svg.contains(">-0.25</text>"));
        assert_eq!(svg, render_svg(&figure()).unwrap());
        assert_eq!(
            render_raster(&figure()).unwrap().to_png().unwrap(),
            render_raster(&figure()).unwrap().to_png().unwrap()
        );
    }

    #[test]
    fn the_raster_carries_the_words_and_long_titles_wrap() {
        let mut f = figure();
        let plain = render_raster(&f).unwrap();
        // The title's row holds ink; the blank band above the plot does not.
        let ink = |image: &RgbImage, rows: std::ops::Range<u32>| {
            rows.flat_map(|y| (0..image.width).map(move |x| (x, y)))
                .filter(|&(x, y)| image.get(x, y) == INK)
                .count()
        };
        assert!(ink(&plain, 12..26) > 40, "the title is drawn");
        assert_eq!(ink(&plain, 0..8), 0);
        f.title = "A title much longer than one panel of four hundred and eighty pixels can hold on one line".into();
        let layout = layout(&f).unwrap();
        let titles: Vec<_> = layout
            .shapes
            .iter()
            .filter_map(|s| match s {
                Shape::Text { size, text, .. } if *size == 16.0 => Some(text.clone()),
                _ => None,
            })
            .collect();
        assert_eq!(titles.len(), 2, "{titles:?}");
        assert_eq!(layout.height_px, FIGURE_HEIGHT_PX + 18);
        assert_eq!(wrap("one two", 1.0, 11.0), vec!["one", "two"]);
        assert_eq!(wrap("", 100.0, 11.0), vec![""]);
    }

    #[test]
    fn bad_bars_are_errors() {
        let mut f = figure();
        f.panels[0].groups[0].bars.pop();
        assert!(layout(&f).unwrap_err().0.contains("1 bars for 2 series"));
        let mut f = figure();
        f.panels[0].groups[1].bars[0].value = f64::NAN;
        assert!(layout(&f).unwrap_err().0.contains("not a finite number"));
    }
}
