//! Area-averaging resize of RGB8 frames to the model's input resolution (OpenCV's INTER_AREA
//! for downscaling): each output pixel is the mean of the source area it covers, with partial
//! source pixels weighted by their covered fraction. Separable: horizontal then vertical, f32
//! accumulation, rounded to nearest. The aspect ratio is not preserved (640×480 → 96×96
//! stretches); normalized image coordinates are unchanged by such a stretch.

use crate::image::RgbImage;
use rayon::prelude::*;

/// For each output index, the source indices it covers and their weights (summing to 1).
fn coverage(source: u32, target: u32) -> Vec<Vec<(usize, f32)>> {
    let scale = source as f64 / target as f64;
    (0..target)
        .map(|o| {
            let start = o as f64 * scale;
            let end = start + scale;
            let mut taps = Vec::new();
            let mut s = start.floor() as usize;
            while (s as f64) < end && s < source as usize {
                let overlap = (end.min(s as f64 + 1.0) - start.max(s as f64)).max(0.0);
                if overlap > 0.0 {
                    taps.push((s, (overlap / scale) as f32));
                }
                s += 1;
            }
            taps
        })
        .collect()
}

/// `frames` resized to `width`×`height`, one after another (a dataset's pixel column), in
/// parallel: every frame is written by one task into its own slice, so the bytes do not depend
/// on the thread count.
pub fn resize_frames(frames: &[&RgbImage], width: u32, height: u32) -> Vec<u8> {
    let frame_bytes = width as usize * height as usize * 3;
    let mut pixels = vec![0u8; frames.len() * frame_bytes];
    pixels
        .par_chunks_mut(frame_bytes.max(1))
        .zip(frames.par_iter())
        .for_each(|(out, frame)| resize_area_into(frame, width, height, out));
    pixels
}

/// Resizes `image` to `width`×`height` into `out` (length `width·height·3`).
pub fn resize_area_into(image: &RgbImage, width: u32, height: u32, out: &mut [u8]) {
    let (sw, sh) = (image.width as usize, image.height as usize);
    let tw = width as usize;
    let columns = coverage(image.width, width);
    let rows = coverage(image.height, height);
    // Horizontal pass: sh × tw × 3 floats.
    let mut horizontal = vec![0f32; sh * tw * 3];
    for y in 0..sh {
        let src = &image.data[y * sw * 3..(y + 1) * sw * 3];
        let dst = &mut horizontal[y * tw * 3..(y + 1) * tw * 3];
        for (x, taps) in columns.iter().enumerate() {
            let mut acc = [0f32; 3];
            for &(s, w) in taps {
                acc[0] += w * src[s * 3] as f32;
                acc[1] += w * src[s * 3 + 1] as f32;
                acc[2] += w * src[s * 3 + 2] as f32;
            }
            dst[x * 3..x * 3 + 3].copy_from_slice(&acc);
        }
    }
    // Vertical pass.
    for (y, taps) in rows.iter().enumerate() {
        let dst = &mut out[y * tw * 3..(y + 1) * tw * 3];
        let mut acc = vec![0f32; tw * 3];
        for &(s, w) in taps {
            let row = &horizontal[s * tw * 3..(s + 1) * tw * 3];
            for (a, v) in acc.iter_mut().zip(row) {
                *a += w * v;
            }
        }
        for (d, a) in dst.iter_mut().zip(&acc) {
            *d = a.round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// Resizes `image` to `width`×`height`.
pub fn resize_area(image: &RgbImage, width: u32, height: u32) -> RgbImage {
    let mut data = vec![0u8; width as usize * height as usize * 3];
    resize_area_into(image, width, height, &mut data);
    RgbImage {
        width,
        height,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_average_by_hand() {
        // 4×2 → 2×1: each output is the mean of a 2×2 block.
        let mut image = RgbImage::filled(4, 2, [0, 0, 0]);
        image.set(0, 0, [100, 0, 0]);
        image.set(1, 1, [100, 8, 0]);
        image.set(3, 0, [0, 0, 255]);
        let out = resize_area(&image, 2, 1);
        assert_eq!(out.get(0, 0), [50, 2, 0]);
        assert_eq!(out.get(1, 0), [0, 0, 64]); // 255/4 = 63.75
        // 3 → 2 columns: output 0 covers source 0 fully and half of 1 (weights 2/3, 1/3).
        let mut row = RgbImage::filled(3, 1, [0, 0, 0]);
        row.set(0, 0, [90, 90, 90]);
        row.set(1, 0, [30, 30, 30]);
        assert_eq!(resize_area(&row, 2, 1).get(0, 0), [70, 70, 70]);
        // Same size is the identity; a constant image stays constant.
        assert_eq!(resize_area(&image, 4, 2), image);
        assert_eq!(
            resize_area(&RgbImage::filled(640, 480, [7, 8, 9]), 96, 96),
            RgbImage::filled(96, 96, [7, 8, 9])
        );
    }
}
