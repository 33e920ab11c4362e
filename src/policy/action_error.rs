//! Teacher-forced per-step action error (the paper's diagnostic): for each real frame the policy
//! predicts its chunk from the ground-truth observation, and the first predicted action (the one
//! receding-horizon control executes) and the whole chunk are compared with the recorded ones
//! after un-normalizing with the dataset's bounds. Position error is the Euclidean norm of the
//! xyz difference in millimetres; total L1 is the unweighted Σ over the 7 DoF of |Δ|.
//!
//! Un-normalization inverts OFT's "bounds_q99": x = ½ (y + 1)(q99 − q01 + 1e-8) + q01;
//! a dimension with q01 = q99 (normalized to 0) maps back to q01.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::error::{PolicyError, Result};
use super::model::PolicyModel;
use super::sample::{PolicyDataset, TargetKind};

/// Per-dimension normalization bounds of the raw actions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ActionBounds {
    pub q01: [f32; 7],
    pub q99: [f32; 7],
}

impl ActionBounds {
    /// The raw action of a normalized one.
    pub fn unnormalize(&self, normalized: &[f32; 7]) -> [f32; 7] {
        let mut out = [0.0; 7];
        for d in 0..7 {
            out[d] = if self.q99[d] == self.q01[d] {
                self.q01[d]
            } else {
                0.5 * (normalized[d] + 1.0) * (self.q99[d] - self.q01[d] + 1e-8) + self.q01[d]
            };
        }
        out
    }
}

/// Mean errors over the evaluated frames.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ActionErrorReport {
    /// Position error of the first action, mm.
    pub first_step_position_mm: f64,
    /// Σ over 7 DoF of |Δ| of the first action, raw units.
    pub first_step_total_l1: f64,
    /// Position error averaged over every step of the chunk, mm.
    pub chunk_position_mm: f64,
    /// Total L1 averaged over every step of the chunk.
    pub chunk_total_l1: f64,
    pub frames: usize,
}

/// Position error (mm, given metres-per-unit `position_unit_m`) and total L1 of two raw actions.
fn errors(a: &[f32; 7], b: &[f32; 7], position_unit_m: f64) -> (f64, f64) {
    let position = (0..3)
        .map(|d| (f64::from(a[d]) - f64::from(b[d])).powi(2))
        .sum::<f64>()
        .sqrt()
        * position_unit_m
        * 1000.0;
    let total = (0..7)
        .map(|d| (f64::from(a[d]) - f64::from(b[d])).abs())
        .sum();
    (position, total)
}

/// Teacher-forced error of `model` on `samples` (action chunks required); translations are in
/// units of `position_unit_m` metres (1.0 for metres).
pub fn teacher_forced_error(
    model: &PolicyModel,
    samples: &PolicyDataset,
    bounds: &ActionBounds,
    position_unit_m: f64,
) -> Result<ActionErrorReport> {
    samples.validate("evaluation", model.config(), &[TargetKind::ActionChunk])?;
    if model.config().action_dim != 7 {
        return Err(PolicyError::InvalidConfig {
            field: "action_dim",
            message: "the action error is defined for 7-DoF actions".into(),
        });
    }
    let (mut first_position, mut first_total, mut chunk_position, mut chunk_total) =
        (0.0, 0.0, 0.0, 0.0);
    let mut chunk_steps = 0usize;
    for group in samples.samples.chunks(64) {
        let images: Vec<_> = group.iter().map(|s| &s.image).collect();
        let instructions: Vec<&str> = group.iter().map(|s| s.instruction.as_str()).collect();
        let proprio: Vec<Option<&[f32]>> = group.iter().map(|s| s.proprio.as_deref()).collect();
        let predictions = model.predict_batch(&images, &instructions, &proprio)?;
        for (sample, chunk) in group.iter().zip(predictions) {
            let truth = sample.action_chunk.as_deref().unwrap_or(&[]);
            for (step, predicted) in chunk.iter().enumerate() {
                let t = &truth[step * 7..step * 7 + 7];
                let t = [t[0], t[1], t[2], t[3], t[4], t[5], t[6]];
                let (p, l) = errors(
                    &bounds.unnormalize(predicted),
                    &bounds.unnormalize(&t),
                    position_unit_m,
                );
                if step == 0 {
                    first_position += p;
                    first_total += l;
                }
                chunk_position += p;
                chunk_total += l;
                chunk_steps += 1;
            }
        }
    }
    let frames = samples.len();
    Ok(ActionErrorReport {
        first_step_position_mm: first_position / frames as f64,
        first_step_total_l1: first_total / frames as f64,
        chunk_position_mm: chunk_position / chunk_steps.max(1) as f64,
        chunk_total_l1: chunk_total / chunk_steps.max(1) as f64,
        frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unnormalize_inverts_bounds_q99() {
        let bounds = ActionBounds {
            q01: [-0.01, -0.02, 0.0, -0.1, -0.1, -0.1, 0.0],
            q99: [0.01, 0.02, 0.0, 0.1, 0.1, 0.1, 1.0],
        };
        let raw = bounds.unnormalize(&[1.0, -1.0, 0.3, 0.0, 0.5, -0.5, 1.0]);
        assert!((raw[0] - 0.01).abs() < 1e-7);
        assert!((raw[1] + 0.02).abs() < 1e-7);
        assert_eq!(raw[2], 0.0); // degenerate dimension maps back to q01
        assert!((raw[4] - 0.05).abs() < 1e-7);
        assert!((raw[6] - 1.0).abs() < 1e-7);
        // 3-4-5 triangle in cm: 50 mm.
        let (p, l) = errors(&[0.03, 0.04, 0.0, 0.0, 0.0, 0.0, 1.0], &[0.0; 7], 1.0);
        assert!((p - 50.0).abs() < 1e-4);
        assert!((l - 1.07).abs() < 1e-6);
    }
}
