//! The policy's data interface: one training sample (a frame at model resolution, its instruction
//! and whichever targets the procedure needs), a dataset of them, and a seeded batch sampler.
//! Units: action chunks are L×7 values normalized to [-1, 1] (row-major, step-major); waypoints
//! are 2K values in normalized image coordinates (`camera::projection`'s convention, interleaved
//! u0 v0 u1 …); `ee_normalized` likewise. The dataset owns its samples; the sampler owns its RNG state.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::config::ModelConfig;
use super::error::{PolicyError, Result};
use crate::image::RgbImage;

/// One frame with its conditioning and targets.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingSample {
    /// The camera frame, already at the model's input resolution.
    pub image: RgbImage,
    /// The task instruction.
    pub instruction: String,
    /// The next L delta actions, L×7 normalized to [-1, 1], step-major.
    pub action_chunk: Option<Vec<f32>>,
    /// The target of h_2D: the 2K normalized waypoint coordinates (GRA), or, for the
    /// no-geometric-path ablation, retargeted delta actions of the width the model's
    /// `aux_output_dim` names.
    pub aux_target: Option<Vec<f32>>,
    /// The current end-effector position, normalized image coordinates (for probes).
    pub ee_normalized: Option<[f32; 2]>,
    /// The robot state at the frame (`crate::episode::proprio`), when recorded; generated
    /// frames have none and the policy reads its learned no-state token for them.
    pub proprio: Option<Vec<f32>>,
}

/// Which target of a sample a procedure reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TargetKind {
    ActionChunk,
    AuxTarget,
}

/// A set of samples.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PolicyDataset {
    pub samples: Vec<TrainingSample>,
}

impl PolicyDataset {
    pub fn new(samples: Vec<TrainingSample>) -> Self {
        Self { samples }
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Checks that every image is at the model resolution and that every sample has the
    /// `required` targets at the model's widths; `name` names the dataset in the error.
    pub fn validate(
        &self,
        name: &'static str,
        config: &ModelConfig,
        required: &[TargetKind],
    ) -> Result<()> {
        if self.samples.is_empty() {
            return Err(PolicyError::Dataset {
                name,
                message: "has no samples".into(),
            });
        }
        for (i, sample) in self.samples.iter().enumerate() {
            check_image(i, &sample.image, config)?;
            for kind in required {
                let (field, value, width) = match kind {
                    TargetKind::ActionChunk => (
                        "action_chunk",
                        &sample.action_chunk,
                        config.action_chunk_values(),
                    ),
                    TargetKind::AuxTarget => {
                        ("aux_target", &sample.aux_target, config.aux_output_dim)
                    }
                };
                match value {
                    None => {
                        return Err(PolicyError::Target {
                            sample: i,
                            field,
                            message: format!("is missing but dataset `{name}` needs it"),
                        });
                    }
                    Some(v) if v.len() != width => {
                        return Err(PolicyError::Target {
                            sample: i,
                            field,
                            message: format!("has {} values, the model expects {width}", v.len()),
                        });
                    }
                    Some(v) if v.iter().any(|x| !x.is_finite()) => {
                        return Err(PolicyError::Target {
                            sample: i,
                            field,
                            message: "contains a non-finite value".into(),
                        });
                    }
                    Some(_) => {}
                }
            }
        }
        Ok(())
    }
}

/// Fails unless `image` is at the model's input resolution.
pub fn check_image(index: usize, image: &RgbImage, config: &ModelConfig) -> Result<()> {
    let expected = (config.image_width_px, config.image_height_px);
    let found = (image.width, image.height);
    if expected != found || image.data.len() != (image.width * image.height * 3) as usize {
        return Err(PolicyError::ImageSize {
            sample: index,
            expected,
            found,
        });
    }
    Ok(())
}

/// Draws batches of sample indices: epochs of a seeded permutation, so every sample is seen once
/// per epoch; a batch may span two epochs.
#[derive(Clone, Debug)]
pub struct BatchSampler {
    len: usize,
    order: Vec<usize>,
    cursor: usize,
    rng: ChaCha8Rng,
}

impl BatchSampler {
    /// A sampler over `len` samples (must be positive) seeded with `seed`.
    pub fn new(len: usize, seed: u64) -> Self {
        Self {
            len,
            order: Vec::new(),
            cursor: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The next `batch_size` indices.
    pub fn next_batch(&mut self, batch_size: usize) -> Vec<usize> {
        let mut batch = Vec::with_capacity(batch_size);
        while batch.len() < batch_size && self.len > 0 {
            if self.cursor == self.order.len() {
                self.order = (0..self.len).collect();
                self.order.shuffle(&mut self.rng);
                self.cursor = 0;
            }
            batch.push(self.order[self.cursor]);
            self.cursor += 1;
        }
        batch
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampler_covers_each_epoch_and_repeats_with_seed() {
        let mut a = BatchSampler::new(10, 7);
        let mut b = BatchSampler::new(10, 7);
        let first: Vec<usize> = (0..2).flat_map(|_| a.next_batch(5)).collect();
        let mut sorted = first.clone();
        sorted.sort();
        assert_eq!(sorted, (0..10).collect::<Vec<_>>());
        let other: Vec<usize> = (0..2).flat_map(|_| b.next_batch(5)).collect();
        assert_eq!(first, other);
        assert_ne!(first, (0..10).collect::<Vec<_>>());
    }

    #[test]
    fn validation_names_the_sample_and_field() {
        let config = ModelConfig::default();
        let sample = TrainingSample {
            image: RgbImage::filled(32, 32, [0, 0, 0]),
            instruction: "x".into(),
            action_chunk: None,
            aux_target: Some(vec![0.0; 3]),
            ee_normalized: None,
            proprio: None,
        };
        let data = PolicyDataset::new(vec![sample]);
        let e = data
            .validate("real", &config, &[TargetKind::AuxTarget])
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("sample 0: field `aux_target` has 3 values")
        );
        let e = data
            .validate("real", &config, &[TargetKind::ActionChunk])
            .unwrap_err();
        assert!(e.to_string().contains("missing"));
    }
}
