//! A trained [`PolicyModel`] behind the world's [`Policy`] trait, for closed-loop evaluation:
//! the observed camera frame is area-resized to the model input (the same resize the dataset
//! builders apply to recorded frames), the model predicts a chunk of L normalized delta actions
//! from the frame, the instruction and the robot state (TCP position and gripper opening, the
//! proprio the datasets record), and each action is un-normalized with the statistics the
//! model was trained with (bounds_q99 inverted, `ActionStats::unnormalize`). Receding horizon
//! is the evaluator's job: it executes the first action and queries again. The policy reads no
//! privileged simulator state. Owns the model and the statistics.

use super::model::PolicyModel;
use crate::episode::ActionStats;
use crate::episode::frame_resize::resize_area;
use crate::episode::proprio::proprio_vector;
use crate::world::WorldError;
use crate::world::evaluate::{Observation, Policy};
use crate::world::task::Task;

/// A learned policy as the evaluator sees it.
pub struct TrainedPolicy {
    name: String,
    model: PolicyModel,
    stats: ActionStats,
}

impl TrainedPolicy {
    /// `name` labels the method in results.
    pub fn new(name: impl Into<String>, model: PolicyModel, stats: ActionStats) -> Self {
        Self {
            name: name.into(),
            model,
            stats,
        }
    }

    /// The raw (un-normalized) chunk for one frame, instruction and robot state (`None` for a
    /// model without proprio input).
    pub fn raw_chunk(
        &self,
        image: &crate::image::RgbImage,
        instruction: &str,
        proprio: Option<&[f32]>,
    ) -> Result<Vec<[f64; 7]>, WorldError> {
        let config = self.model.config();
        let (width, height) = (config.image_width_px, config.image_height_px);
        let resized;
        let input = if (image.width, image.height) == (width, height) {
            image
        } else {
            resized = resize_area(image, width, height);
            &resized
        };
        let chunk = self
            .model
            .predict(input, instruction, proprio)
            .map_err(|error| WorldError::Shape {
                what: format!("policy `{}`", self.name),
                message: error.to_string(),
            })?;
        Ok(chunk
            .iter()
            .map(|a| {
                let normalized: [f64; 7] = std::array::from_fn(|d| f64::from(a[d]));
                self.stats.unnormalize(&normalized)
            })
            .collect())
    }
}

impl Policy for TrainedPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&mut self, _task: Task, _trial_seed: u64) -> Result<(), WorldError> {
        // Inference is deterministic and stateless between queries.
        Ok(())
    }

    fn act(&mut self, observation: &Observation<'_>) -> Result<Vec<[f64; 7]>, WorldError> {
        // The robot state as the dataset builders record it (TCP position, gripper opening).
        let state = proprio_vector(observation.ee_pose, observation.gripper_width_m);
        let proprio = (self.model.config().proprio_dim > 0).then_some(&state[..]);
        self.raw_chunk(observation.image, observation.instruction, proprio)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::NormalizationParams;
    use crate::image::RgbImage;
    use crate::policy::{ModelConfig, Tokenizer};

    #[test]
    fn chunks_are_unnormalized_with_the_saved_statistics() {
        let config = ModelConfig {
            action_chunk_len: 3,
            ..ModelConfig::default()
        };
        let tokenizer = Tokenizer::from_instructions(["put the cube on the pad"], 64).unwrap();
        let model = PolicyModel::new(config, tokenizer, 3).unwrap();
        let raw: Vec<[f64; 7]> = (0..20)
            .map(|i| {
                let x = i as f64 / 19.0;
                [0.01 * x, -0.02 * x, 0.0, 0.1 * x, 0.0, 0.0, (i % 2) as f64]
            })
            .collect();
        let stats = ActionStats::compute(&raw, &NormalizationParams::default()).unwrap();
        let image = RgbImage::filled(64, 48, [120, 90, 60]);
        let normalized = model
            .predict(
                &resize_area(&image, 32, 32),
                "put the cube on the pad",
                None,
            )
            .unwrap();
        let policy = TrainedPolicy::new("gra", model, stats.clone());
        let chunk = policy
            .raw_chunk(&image, "put the cube on the pad", None)
            .unwrap();
        assert_eq!(chunk.len(), 3);
        for (n, a) in normalized.iter().zip(&chunk) {
            let expected = stats.unnormalize(&std::array::from_fn(|d| f64::from(n[d])));
            assert_eq!(a, &expected);
            // dz is constant in the data: it maps back to its constant, 0.
            assert_eq!(a[2], 0.0);
        }
    }
}
