//! `meta/stats.json`: per feature `min`, `max`, `mean`, `std` (population) and `count`, the
//! statistics LeRobot's policies normalize with (`src/lerobot/datasets/compute_stats.py`).
//! Vectors get one value per dimension; images one per channel over every pixel of every
//! frame, in [0, 1] and shaped `[3][1][1]` as LeRobot keeps them (LeRobot samples and
//! downsizes frames for this; here all are used, so the numbers are exact and reproducible).
//! LeRobot's approximate quantiles (`q01` … `q99`) are not written: a policy that normalizes
//! by quantiles needs them added (LeRobot's `augment_quantile_stats`).

use crate::image::RgbImage;
use serde_json::{Value, json};

/// Statistics of one feature, one entry per dimension (per channel for images).
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureStats {
    pub min: Vec<f64>,
    pub max: Vec<f64>,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    pub count: usize,
}

/// Statistics of `rows` rows of `width` values each (row-major `values`).
pub fn vector_stats(values: &[f64], width: usize) -> FeatureStats {
    let rows = values.len().checked_div(width).unwrap_or(0);
    let mut min = vec![f64::INFINITY; width];
    let mut max = vec![f64::NEG_INFINITY; width];
    let mut sum = vec![0.0; width];
    let mut sum_squares = vec![0.0; width];
    for row in values.chunks_exact(width) {
        for (d, &v) in row.iter().enumerate() {
            min[d] = min[d].min(v);
            max[d] = max[d].max(v);
            sum[d] += v;
            sum_squares[d] += v * v;
        }
    }
    finish(min, max, sum, sum_squares, rows, rows)
}

/// Per-channel statistics of every pixel of `frames`, values scaled to [0, 1]; `count` is the
/// number of frames (as LeRobot counts it).
pub fn image_stats<'a>(frames: impl Iterator<Item = &'a RgbImage>) -> FeatureStats {
    let mut min = [u8::MAX; 3];
    let mut max = [0u8; 3];
    let mut sum = [0u64; 3];
    let mut sum_squares = [0u64; 3];
    let (mut pixels, mut count) = (0usize, 0usize);
    for frame in frames {
        count += 1;
        for pixel in frame.data.chunks_exact(3) {
            for c in 0..3 {
                let v = pixel[c];
                min[c] = min[c].min(v);
                max[c] = max[c].max(v);
                sum[c] += v as u64;
                sum_squares[c] += (v as u64) * (v as u64);
            }
            pixels += 1;
        }
    }
    let scale = |v: u8| v as f64 / 255.0;
    finish(
        min.iter().map(|&v| scale(v)).collect(),
        max.iter().map(|&v| scale(v)).collect(),
        sum.iter().map(|&s| s as f64 / 255.0).collect(),
        sum_squares
            .iter()
            .map(|&s| s as f64 / (255.0 * 255.0))
            .collect(),
        pixels,
        count,
    )
}

fn finish(
    min: Vec<f64>,
    max: Vec<f64>,
    sum: Vec<f64>,
    sum_squares: Vec<f64>,
    n: usize,
    count: usize,
) -> FeatureStats {
    let n_f = n.max(1) as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / n_f).collect();
    let std = (sum_squares.iter().zip(&mean))
        .map(|(sq, m)| (sq / n_f - m * m).max(0.0).sqrt())
        .collect();
    FeatureStats {
        min,
        max,
        mean,
        std,
        count,
    }
}

impl FeatureStats {
    /// The JSON object of `stats.json`; `image` nests each channel's value as `[[v]]`.
    pub fn to_json(&self, image: bool) -> Value {
        let shape = |values: &[f64]| -> Value {
            if image {
                Value::Array(values.iter().map(|&v| json!([[v]])).collect())
            } else {
                json!(values)
            }
        };
        json!({
            "min": shape(&self.min),
            "max": shape(&self.max),
            "mean": shape(&self.mean),
            "std": shape(&self.std),
            "count": [self.count],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_statistics_are_per_dimension_and_population_std() {
        let s = vector_stats(&[1.0, 10.0, 3.0, 10.0], 2);
        assert_eq!(s.min, vec![1.0, 10.0]);
        assert_eq!(s.max, vec![3.0, 10.0]);
        assert_eq!(s.mean, vec![2.0, 10.0]);
        assert_eq!(s.std, vec![1.0, 0.0]);
        assert_eq!(s.count, 2);
    }

    #[test]
    fn image_statistics_are_per_channel_in_unit_range() {
        let mut frame = RgbImage::filled(2, 1, [0, 255, 51]);
        frame.set(1, 0, [255, 255, 51]);
        let s = image_stats([&frame].into_iter());
        assert_eq!(s.min, vec![0.0, 1.0, 0.2]);
        assert_eq!(s.mean, vec![0.5, 1.0, 0.2]);
        assert_eq!(s.std[0], 0.5);
        assert_eq!(s.count, 1);
        assert_eq!(s.to_json(true)["mean"], json!([[[0.5]], [[1.0]], [[0.2]]]));
    }
}
