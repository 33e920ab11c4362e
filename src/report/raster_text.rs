//! Text in the PNG figures: the X11 "misc-fixed" bitmap fonts that `embedded-graphics` ships
//! (the ISO 8859-7 sets: ASCII, Greek — Δ, σ, λ, φ —, ±, ·, °), at the size nearest the
//! shape's, drawn into an [`RgbImage`] with the SVG's anchors and baseline. A character the
//! fonts lack is written as its ASCII spelling (→ as `->`, − and — as `-`, ≥ as `>=`, × as
//! `x`), so a PNG says what its SVG says, in a narrower alphabet. Deterministic: whole pixels,
//! no antialiasing, no system font.

use super::figure::Anchor;
use crate::image::RgbImage;
use embedded_graphics::mono_font::iso_8859_7::{FONT_6X10, FONT_6X12, FONT_7X13, FONT_9X15};
use embedded_graphics::mono_font::{MonoFont, MonoTextStyle};
use embedded_graphics::pixelcolor::Rgb888;
use embedded_graphics::prelude::*;
use embedded_graphics::text::{Alignment, Baseline, Text, TextStyleBuilder};

/// The font drawn for a text of `size` pixels (the SVG's `font-size`).
fn font(size: f64) -> &'static MonoFont<'static> {
    if size < 10.5 {
        &FONT_6X10
    } else if size < 12.5 {
        &FONT_6X12
    } else if size < 14.5 {
        &FONT_7X13
    } else {
        &FONT_9X15
    }
}

/// `text` in the fonts' alphabet: characters they lack spelled in ASCII.
pub fn drawable(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '→' => out.push_str("->"),
            '←' => out.push_str("<-"),
            '−' | '–' | '—' => out.push('-'),
            '≥' => out.push_str(">="),
            '≤' => out.push_str("<="),
            '×' => out.push('x'),
            '…' => out.push_str("..."),
            '≈' => out.push('~'),
            '‘' | '’' => out.push('\''),
            '“' | '”' => out.push('"'),
            _ => out.push(c),
        }
    }
    out
}

/// The advance of one glyph of `font`, pixels.
fn glyph_width(font: &MonoFont<'_>) -> u32 {
    font.character_size.width + font.character_spacing
}

/// The width in pixels of `text` drawn at `size`.
pub fn text_width(text: &str, size: f64) -> f64 {
    f64::from(glyph_width(font(size)) * drawable(text).chars().count() as u32)
}

/// An [`RgbImage`] as a drawing target; pixels outside it are dropped. A turned canvas maps
/// the text's pixel (u, v) to (x0 + v, y0 − u): its lines run up the image from (x0, y0), the
/// glyphs' tops towards the left.
struct Canvas<'a> {
    image: &'a mut RgbImage,
    turned_at: Option<(i64, i64)>,
}

impl OriginDimensions for Canvas<'_> {
    fn size(&self) -> Size {
        Size::new(self.image.width, self.image.height)
    }
}

impl DrawTarget for Canvas<'_> {
    type Color = Rgb888;
    type Error = std::convert::Infallible;

    fn draw_iter<I>(&mut self, pixels: I) -> Result<(), Self::Error>
    where
        I: IntoIterator<Item = Pixel<Self::Color>>,
    {
        let (width, height) = (i64::from(self.image.width), i64::from(self.image.height));
        for Pixel(point, colour) in pixels {
            let (u, v) = (i64::from(point.x), i64::from(point.y));
            let (x, y) = match self.turned_at {
                None => (u, v),
                Some((x0, y0)) => (x0 + v, y0 - u),
            };
            if (0..width).contains(&x) && (0..height).contains(&y) {
                self.image
                    .set(x as u32, y as u32, [colour.r(), colour.g(), colour.b()]);
            }
        }
        Ok(())
    }
}

/// Draws `text` as the SVG does: `(x, y)` is the anchor on the baseline; a vertical text is
/// turned 90° counter-clockwise about it (read bottom to top).
#[allow(clippy::too_many_arguments)]
pub fn draw_text(
    image: &mut RgbImage,
    x: f64,
    y: f64,
    text: &str,
    size: f64,
    anchor: Anchor,
    vertical: bool,
    rgb: [u8; 3],
) {
    let font = font(size);
    let text = drawable(text);
    let style = MonoTextStyle::new(font, Rgb888::new(rgb[0], rgb[1], rgb[2]));
    let alignment = match anchor {
        Anchor::Start => Alignment::Left,
        Anchor::Middle => Alignment::Center,
        Anchor::End => Alignment::Right,
    };
    // Infallible: the canvas drops what falls outside.
    if !vertical {
        let layout = TextStyleBuilder::new()
            .alignment(alignment)
            .baseline(Baseline::Alphabetic)
            .build();
        let point = Point::new(x.round() as i32, y.round() as i32);
        let mut canvas = Canvas {
            image,
            turned_at: None,
        };
        let _ = Text::with_text_style(&text, point, style, layout).draw(&mut canvas);
        return;
    }
    // Turned: the glyph cells' tops lie `baseline` pixels left of x, the line starts at the
    // anchor's distance below y.
    let width = f64::from(glyph_width(font) * text.chars().count() as u32);
    let start = match anchor {
        Anchor::Start => 0.0,
        Anchor::Middle => width / 2.0,
        Anchor::End => width,
    };
    let mut canvas = Canvas {
        image,
        turned_at: Some((
            (x - f64::from(font.baseline)).round() as i64,
            (y + start).round() as i64,
        )),
    };
    let top = TextStyleBuilder::new().baseline(Baseline::Top).build();
    let _ = Text::with_text_style(&text, Point::zero(), style, top).draw(&mut canvas);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inked(image: &RgbImage) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        for y in 0..image.height {
            for x in 0..image.width {
                if image.get(x, y) != [255, 255, 255] {
                    out.push((x, y));
                }
            }
        }
        out
    }

    fn extent(points: &[(u32, u32)]) -> (u32, u32, u32, u32) {
        let xs = points.iter().map(|p| p.0);
        let ys = points.iter().map(|p| p.1);
        (
            xs.clone().min().unwrap(),
            ys.clone().min().unwrap(),
            xs.max().unwrap(),
            ys.max().unwrap(),
        )
    }

    #[test]
    fn missing_characters_are_spelled_in_ascii_and_greek_is_kept() {
        assert_eq!(drawable("S→R − 3 ≥ 2 × σ"), "S->R - 3 >= 2 x σ");
        assert_eq!(drawable("Δ ± ·"), "Δ ± ·");
        assert_eq!(text_width("ab", 11.0), 12.0);
        assert_eq!(text_width("a→b", 16.0), 36.0);
    }

    #[test]
    fn text_sits_on_its_baseline_at_its_anchor() {
        let mut image = RgbImage::filled(200, 60, [255, 255, 255]);
        draw_text(
            &mut image,
            100.0,
            40.0,
            "HHHH",
            11.0,
            Anchor::Middle,
            false,
            [0, 0, 0],
        );
        let (x0, y0, x1, y1) = extent(&inked(&image));
        // Centred on x = 100 (4 glyphs of 6 px), the capitals standing on row 40.
        assert!(
            (x0 as i32 - 88).abs() <= 2 && (x1 as i32 - 111).abs() <= 2,
            "{x0}..{x1}"
        );
        assert!((37..=40).contains(&y1) && y0 + 5 < y1, "{y0}..{y1}");
        let mut end = RgbImage::filled(200, 60, [255, 255, 255]);
        draw_text(
            &mut end,
            100.0,
            40.0,
            "HHHH",
            11.0,
            Anchor::End,
            false,
            [9, 9, 9],
        );
        let (_, _, x1, _) = extent(&inked(&end));
        assert!((96..=100).contains(&x1), "{x1}");
    }

    #[test]
    fn vertical_text_reads_bottom_to_top_left_of_its_baseline() {
        let mut image = RgbImage::filled(60, 200, [255, 255, 255]);
        draw_text(
            &mut image,
            30.0,
            100.0,
            "HHHH",
            11.0,
            Anchor::Middle,
            true,
            [0, 0, 0],
        );
        let (x0, y0, x1, y1) = extent(&inked(&image));
        // 24 px of text centred on y = 100, the glyphs' tops towards the left of x = 30.
        assert!(y1 - y0 >= 20 && y1 - y0 <= 24, "{y0}..{y1}");
        assert!((((y0 + y1) / 2) as i32 - 100).abs() <= 2);
        assert!(x1 <= 30 && x0 + 5 < x1 && x0 >= 20, "{x0}..{x1}");
        // A level "L" has its foot at the bottom right; turned, the foot lies towards the
        // baseline (right) and up the image (its end).
        let mut l = RgbImage::filled(60, 60, [255, 255, 255]);
        draw_text(
            &mut l,
            30.0,
            30.0,
            "L",
            11.0,
            Anchor::Start,
            true,
            [0, 0, 0],
        );
        let points = inked(&l);
        let (_, y0, x1, y1) = extent(&points);
        let foot: Vec<_> = points.iter().filter(|p| p.0 == x1).collect();
        assert!(foot.len() > 2, "the foot is a column of pixels: {foot:?}");
        let stem: Vec<_> = points.iter().filter(|p| p.1 == y1).collect();
        assert!(
            stem.len() > 4,
            "the stem runs along the bottom row: {stem:?}"
        );
        assert!(y0 < y1);
    }
}
