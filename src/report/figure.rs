//! Bar-chart figures (the preservation-gap figure): panels of grouped bars with optional
//! error whiskers, laid out once as drawing primitives in pixel coordinates ([`Layout`], also
//! what [`super::heat_map`] lays out) and written as SVG or as a PNG raster of the same shapes
//! and words (title, axis ticks, group labels, legend, value labels; the raster's text in
//! bitmap fonts, [`super::raster_text`]).
//!
//! Everything is deterministic: numbers are written with fixed decimals, shapes are snapped
//! to whole pixels in the raster, and nothing depends on the clock, the machine or map order.
//! Plain data in, text or pixels out: this module knows nothing of recipes or stores.

use super::raster_text::draw_text;
use crate::image::RgbImage;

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

/// Lays the figure out.
pub fn layout(figure: &Figure) -> Result<Layout, FigureError> {
    check(figure)?;
    let width_px = PANEL_WIDTH_PX * figure.panels.len() as u32;
    let lines = wrap(&figure.title, f64::from(width_px) - 16.0, 16.0);
    // A title of several lines pushes the panels down.
    let drop = TITLE_LINE_HEIGHT * (lines.len() - 1) as f64;
    let mut shapes: Vec<Shape> = lines
        .into_iter()
        .enumerate()
        .map(|(i, line)| {
            let y = 24.0 + TITLE_LINE_HEIGHT * i as f64;
            Shape::text(f64::from(width_px) / 2.0, y, line, 16.0, Anchor::Middle)
        })
        .collect();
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

fn layout_panel(panel: &BarChart, left: f64, drop: f64, shapes: &mut Vec<Shape>) {
    let plot_left = left + MARGIN_LEFT;
    let plot_right = left + f64::from(PANEL_WIDTH_PX) - MARGIN_RIGHT;
    let plot_top = drop + TITLE_HEIGHT + MARGIN_TOP;
    let plot_bottom = drop + f64::from(FIGURE_HEIGHT_PX) - MARGIN_BOTTOM;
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
    let low = (low / step).floor() * step;
    let high = (high / step).ceil() * step;
    let y_of = |v: f64| plot_bottom - (v - low) / (high - low) * (plot_bottom - plot_top);

    shapes.push(Shape::Text {
        x: (plot_left + plot_right) / 2.0,
        y: drop + TITLE_HEIGHT + 20.0,
        text: panel.title.clone(),
        size: 13.0,
        anchor: Anchor::Middle,
        vertical: false,
        rgb: INK,
    });
    // Grid lines and ticks.
    let decimals = tick_decimals(step);
    let ticks = ((high - low) / step).round() as i64;
    for i in 0..=ticks {
        let v = low + step * i as f64;
        let y = y_of(v);
        shapes.push(Shape::Line {
            x1: plot_left,
            y1: y,
            x2: plot_right,
            y2: y,
            rgb: GRID,
        });
        shapes.push(Shape::Text {
            x: plot_left - 6.0,
            y: y + 4.0,
            text: format!("{v:.decimals$}"),
            size: 11.0,
            anchor: Anchor::End,
            vertical: false,
            rgb: INK,
        });
    }
    shapes.push(Shape::Text {
        x: left + 16.0,
        y: (plot_top + plot_bottom) / 2.0,
        text: panel.y_label.clone(),
        size: 11.0,
        anchor: Anchor::Middle,
        vertical: true,
        rgb: INK,
    });
    // Bars, whiskers, value labels, group labels.
    let groups = panel.groups.len().max(1) as f64;
    let group_width = (plot_right - plot_left) / groups;
    let series = panel.series.len().max(1) as f64;
    let bar_width = group_width * 0.7 / series;
    let zero = y_of(0.0);
    for (g, group) in panel.groups.iter().enumerate() {
        let group_left = plot_left + group_width * g as f64 + group_width * 0.15;
        for (s, bar) in group.bars.iter().enumerate() {
            let x = group_left + bar_width * s as f64;
            let y = y_of(bar.value);
            shapes.push(Shape::Rect {
                x,
                y: y.min(zero),
                width: bar_width,
                height: (zero - y).abs(),
                rgb: panel.series[s].rgb,
            });
            let centre = x + bar_width / 2.0;
            if let Some((whisker_low, whisker_high)) = bar.whisker {
                let (top, bottom) = (y_of(whisker_high), y_of(whisker_low));
                shapes.push(Shape::Line {
                    x1: centre,
                    y1: top,
                    x2: centre,
                    y2: bottom,
                    rgb: INK,
                });
                for end in [top, bottom] {
                    shapes.push(Shape::Line {
                        x1: centre - bar_width / 4.0,
                        y1: end,
                        x2: centre + bar_width / 4.0,
                        y2: end,
                        rgb: INK,
                    });
                }
            }
            let label_y = if bar.value >= 0.0 {
                y_of(bar.extent().1.max(bar.value)) - 4.0
            } else {
                y_of(bar.extent().0.min(bar.value)) + 12.0
            };
            shapes.push(Shape::Text {
                x: centre,
                y: label_y,
                text: format!("{:.2}", bar.value),
                size: 9.0,
                anchor: Anchor::Middle,
                vertical: false,
                rgb: INK,
            });
        }
        // A label `a · b` is written on two lines, so that long labels of narrow groups do not
        // run into each other.
        for (line, text) in group.label.split(" · ").enumerate() {
            shapes.push(Shape::Text {
                x: plot_left + group_width * (g as f64 + 0.5),
                y: plot_bottom + 14.0 + 12.0 * line as f64,
                text: text.to_string(),
                size: 10.0,
                anchor: Anchor::Middle,
                vertical: false,
                rgb: INK,
            });
        }
    }
    // Axes.
    shapes.push(Shape::Line {
        x1: plot_left,
        y1: zero,
        x2: plot_right,
        y2: zero,
        rgb: INK,
    });
    shapes.push(Shape::Line {
        x1: plot_left,
        y1: plot_top,
        x2: plot_left,
        y2: plot_bottom,
        rgb: INK,
    });
    // Legend: a swatch and a label per series, under the group labels.
    for (s, entry) in panel.series.iter().enumerate() {
        let x = plot_left + 110.0 * s as f64;
        let y = plot_bottom + 42.0;
        shapes.push(Shape::Rect {
            x,
            y,
            width: 12.0,
            height: 12.0,
            rgb: entry.rgb,
        });
        shapes.push(Shape::Text {
            x: x + 16.0,
            y: y + 10.0,
            text: entry.label.clone(),
            size: 11.0,
            anchor: Anchor::Start,
            vertical: false,
            rgb: INK,
        });
    }
}

fn xml_escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn hex(rgb: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", rgb[0], rgb[1], rgb[2])
}

impl Layout {
    /// The shapes as an SVG document.
    pub fn svg(&self) -> String {
        let mut out = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\">\n<rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"{bg}\"/>\n",
            w = self.width_px,
            h = self.height_px,
            bg = hex(BACKGROUND)
        );
        for shape in &self.shapes {
            match shape {
                Shape::Rect {
                    x,
                    y,
                    width,
                    height,
                    rgb,
                } => out.push_str(&format!(
                    "<rect x=\"{x:.2}\" y=\"{y:.2}\" width=\"{width:.2}\" height=\"{height:.2}\" fill=\"{}\"/>\n",
                    hex(*rgb)
                )),
                Shape::Line {
                    x1,
                    y1,
                    x2,
                    y2,
                    rgb,
                } => out.push_str(&format!(
                    "<line x1=\"{x1:.2}\" y1=\"{y1:.2}\" x2=\"{x2:.2}\" y2=\"{y2:.2}\" stroke=\"{}\" stroke-width=\"1\"/>\n",
                    hex(*rgb)
                )),
                Shape::Text {
                    x,
                    y,
                    text,
                    size,
                    anchor,
                    vertical,
                    rgb,
                } => {
                    let anchor = match anchor {
                        Anchor::Start => "start",
                        Anchor::Middle => "middle",
                        Anchor::End => "end",
                    };
                    let turn = if *vertical {
                        format!(" transform=\"rotate(-90 {x:.2} {y:.2})\"")
                    } else {
                        String::new()
                    };
                    let fill = if *rgb == INK {
                        String::new()
                    } else {
                        format!(" fill=\"{}\"", hex(*rgb))
                    };
                    out.push_str(&format!(
                        "<text x=\"{x:.2}\" y=\"{y:.2}\" font-size=\"{size}\" text-anchor=\"{anchor}\"{turn}{fill}>{}</text>\n",
                        xml_escape(text)
                    ));
                }
            }
        }
        out.push_str("</svg>\n");
        out
    }

    /// The shapes rasterised: rectangles filled, lines one pixel wide, texts in bitmap fonts.
    pub fn raster(&self) -> RgbImage {
        let mut image = RgbImage::filled(self.width_px, self.height_px, BACKGROUND);
        let (w, h) = (i64::from(self.width_px), i64::from(self.height_px));
        let put = |image: &mut RgbImage, x: i64, y: i64, rgb: [u8; 3]| {
            if (0..w).contains(&x) && (0..h).contains(&y) {
                image.set(x as u32, y as u32, rgb);
            }
        };
        for shape in &self.shapes {
            match shape {
                Shape::Rect {
                    x,
                    y,
                    width,
                    height,
                    rgb,
                } => {
                    let (x0, y0) = (x.round() as i64, y.round() as i64);
                    let (x1, y1) = ((x + width).round() as i64, (y + height).round() as i64);
                    for py in y0..y1.max(y0 + 1) {
                        for px in x0..x1 {
                            put(&mut image, px, py, *rgb);
                        }
                    }
                }
                Shape::Line {
                    x1,
                    y1,
                    x2,
                    y2,
                    rgb,
                } => {
                    let steps = (x2 - x1).abs().max((y2 - y1).abs()).ceil().max(1.0) as i64;
                    for i in 0..=steps {
                        let t = i as f64 / steps as f64;
                        put(
                            &mut image,
                            (x1 + (x2 - x1) * t).round() as i64,
                            (y1 + (y2 - y1) * t).round() as i64,
                            *rgb,
                        );
                    }
                }
                Shape::Text {
                    x,
                    y,
                    text,
                    size,
                    anchor,
                    vertical,
                    rgb,
                } => draw_text(&mut image, *x, *y, text, *size, *anchor, *vertical, *rgb),
            }
        }
        image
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
