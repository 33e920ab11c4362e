//! A [`Layout`] painted: written as an SVG document, or rasterised into an [`RgbImage`]
//! (rectangles filled, lines one pixel wide, texts in the bitmap fonts of
//! [`super::super::raster_text`]). Both read the shapes through one match, [`Layout::paint`].

use super::{Anchor, BACKGROUND, INK, Layout, Shape};
use crate::image::RgbImage;
use crate::report::raster_text::draw_text;

/// Text escaped for XML.
fn xml_escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// `#rrggbb`.
fn hex(rgb: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", rgb[0], rgb[1], rgb[2])
}

/// What a layout's shapes are painted onto, one primitive at a time: the SVG text and the
/// raster (so that both read the shapes through one match).
trait Painter {
    fn rect(&mut self, x: f64, y: f64, size: (f64, f64), rgb: [u8; 3]);
    fn line(&mut self, from: (f64, f64), to: (f64, f64), rgb: [u8; 3]);
    fn text(&mut self, at: (f64, f64), text: &str, style: TextStyle);
}

/// How a text is written: its size, where its anchor is, whether it reads bottom to top, its
/// colour.
#[derive(Clone, Copy)]
struct TextStyle {
    size: f64,
    anchor: Anchor,
    vertical: bool,
    rgb: [u8; 3],
}

/// An SVG document being written.
struct SvgPainter(String);

impl Painter for SvgPainter {
    fn rect(&mut self, x: f64, y: f64, (width, height): (f64, f64), rgb: [u8; 3]) {
        self.0.push_str(&format!(
            "<rect x=\"{x:.2}\" y=\"{y:.2}\" width=\"{width:.2}\" height=\"{height:.2}\" fill=\"{}\"/>\n",
            hex(rgb)
        ));
    }

    fn line(&mut self, (x1, y1): (f64, f64), (x2, y2): (f64, f64), rgb: [u8; 3]) {
        self.0.push_str(&format!(
            "<line x1=\"{x1:.2}\" y1=\"{y1:.2}\" x2=\"{x2:.2}\" y2=\"{y2:.2}\" stroke=\"{}\" stroke-width=\"1\"/>\n",
            hex(rgb)
        ));
    }

    fn text(&mut self, (x, y): (f64, f64), text: &str, style: TextStyle) {
        let anchor = match style.anchor {
            Anchor::Start => "start",
            Anchor::Middle => "middle",
            Anchor::End => "end",
        };
        let turn = if style.vertical {
            format!(" transform=\"rotate(-90 {x:.2} {y:.2})\"")
        } else {
            String::new()
        };
        let fill = if style.rgb == INK {
            String::new()
        } else {
            format!(" fill=\"{}\"", hex(style.rgb))
        };
        self.0.push_str(&format!(
            "<text x=\"{x:.2}\" y=\"{y:.2}\" font-size=\"{}\" text-anchor=\"{anchor}\"{turn}{fill}>{}</text>\n",
            style.size,
            xml_escape(text)
        ));
    }
}

/// A raster being painted: rectangles filled, lines one pixel wide, texts in bitmap fonts.
struct RasterPainter(RgbImage);

impl RasterPainter {
    /// Sets a pixel given in signed coordinates, dropping those outside the image.
    fn put(&mut self, x: i64, y: i64, rgb: [u8; 3]) {
        let (w, h) = (i64::from(self.0.width), i64::from(self.0.height));
        if (0..w).contains(&x) && (0..h).contains(&y) {
            self.0.set(x as u32, y as u32, rgb);
        }
    }
}

impl Painter for RasterPainter {
    fn rect(&mut self, x: f64, y: f64, (width, height): (f64, f64), rgb: [u8; 3]) {
        let (x0, y0) = (x.round() as i64, y.round() as i64);
        let (x1, y1) = ((x + width).round() as i64, (y + height).round() as i64);
        for py in y0..y1.max(y0 + 1) {
            for px in x0..x1 {
                self.put(px, py, rgb);
            }
        }
    }

    fn line(&mut self, (x1, y1): (f64, f64), (x2, y2): (f64, f64), rgb: [u8; 3]) {
        let steps = (x2 - x1).abs().max((y2 - y1).abs()).ceil().max(1.0) as i64;
        for i in 0..=steps {
            let t = i as f64 / steps as f64;
            self.put(
                (x1 + (x2 - x1) * t).round() as i64,
                (y1 + (y2 - y1) * t).round() as i64,
                rgb,
            );
        }
    }

    fn text(&mut self, (x, y): (f64, f64), text: &str, style: TextStyle) {
        let TextStyle {
            size,
            anchor,
            vertical,
            rgb,
        } = style;
        draw_text(&mut self.0, x, y, text, size, anchor, vertical, rgb);
    }
}

impl Layout {
    /// Paints every shape, in order.
    fn paint(&self, painter: &mut impl Painter) {
        for shape in &self.shapes {
            match shape {
                Shape::Rect {
                    x,
                    y,
                    width,
                    height,
                    rgb,
                } => painter.rect(*x, *y, (*width, *height), *rgb),
                Shape::Line {
                    x1,
                    y1,
                    x2,
                    y2,
                    rgb,
                } => painter.line((*x1, *y1), (*x2, *y2), *rgb),
                Shape::Text {
                    x,
                    y,
                    text,
                    size,
                    anchor,
                    vertical,
                    rgb,
                } => {
                    let style = TextStyle {
                        size: *size,
                        anchor: *anchor,
                        vertical: *vertical,
                        rgb: *rgb,
                    };
                    painter.text((*x, *y), text, style)
                }
            }
        }
    }

    /// The shapes as an SVG document.
    pub fn svg(&self) -> String {
        let mut svg = SvgPainter(format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\">\n<rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"{bg}\"/>\n",
            w = self.width_px,
            h = self.height_px,
            bg = hex(BACKGROUND)
        ));
        self.paint(&mut svg);
        svg.0.push_str("</svg>\n");
        svg.0
    }

    /// The shapes rasterised: rectangles filled, lines one pixel wide, texts in bitmap fonts.
    pub fn raster(&self) -> RgbImage {
        let mut raster = RasterPainter(RgbImage::filled(self.width_px, self.height_px, BACKGROUND));
        self.paint(&mut raster);
        raster.0
    }
}
