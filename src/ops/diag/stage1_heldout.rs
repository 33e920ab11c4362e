//! `diag.stage1_heldout`: Stage 1's held-out waypoint error: h_2D's K predicted future EE
//! positions on frames of held-out episodes against their geometric ground truth, in pixels of
//! the native camera (mean absolute error per coordinate, and mean Euclidean distance) and as a
//! percentage of the image width; beside it, the error of predicting the evaluation set's mean
//! waypoints (the floor a trained head must beat). Output `cell`.

use crate::engine::op::{Determinism, OpError, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::ops::model_tree::{read_dataset, read_model};
use crate::policy::row_image;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Stage1HeldoutParams {}

pub struct Stage1Heldout;

/// (mean |Δ| per coordinate, mean Euclidean distance), pixels.
fn errors_px(predictions: &[Vec<f32>], targets: &[&[f32]], w: f64, h: f64) -> (f64, f64) {
    let (mut abs, mut distance, mut points) = (0.0, 0.0, 0usize);
    for (p, t) in predictions.iter().zip(targets) {
        for (pp, tt) in p.chunks_exact(2).zip(t.chunks_exact(2)) {
            let du = f64::from(pp[0] - tt[0]) * w;
            let dv = f64::from(pp[1] - tt[1]) * h;
            abs += (du.abs() + dv.abs()) / 2.0;
            distance += (du * du + dv * dv).sqrt();
            points += 1;
        }
    }
    let n = points.max(1) as f64;
    (abs / n, distance / n)
}

impl TypedOp for Stage1Heldout {
    type Params = Stage1HeldoutParams;
    const NAME: &'static str = "diag.stage1_heldout";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "Stage 1 held-out waypoint MAE in px and % of image width (output `cell`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &Stage1HeldoutParams) -> Resources {
        Resources::training()
    }

    fn signature(_params: &Stage1HeldoutParams) -> Signature {
        Signature::new(&["model", "dataset"], &["cell"]).files(&[("cell", "json")])
    }

    fn determinism(_params: &Stage1HeldoutParams) -> Determinism {
        Determinism::MetricStable {
            abs: 1e-3,
            rel: 1e-3,
        }
    }

    fn run(_params: &Stage1HeldoutParams, ctx: &mut RunContext<'_>) -> Result<(), OpError> {
        let (model, _) = read_model(ctx, "model")?;
        let data = read_dataset(ctx, "dataset")?;
        let width = 2 * data.info.horizon;
        if model.config().aux_output_dim != width {
            return Err(OpError::new(format!(
                "input `model`: h_2D predicts {} values, the dataset's K = {} waypoints are {width}",
                model.config().aux_output_dim,
                data.info.horizon
            ))
            .with_hint("connect a Stage 1 model trained with aux_target = \"waypoints\""));
        }
        if data.is_empty() {
            return Err(OpError::new("input `dataset` has no frames"));
        }
        let (w, h) = (
            model.config().image_width_px,
            model.config().image_height_px,
        );
        let mut predictions = Vec::with_capacity(data.len());
        for start in (0..data.len()).step_by(64) {
            let images: Vec<_> = (start..(start + 64).min(data.len()))
                .map(|i| row_image(&data, i, w, h))
                .collect();
            predictions.extend(model.predict_aux(&images.iter().collect::<Vec<_>>())?);
        }
        let targets: Vec<&[f32]> = (0..data.len()).map(|i| data.sample_waypoints(i)).collect();
        let mut mean = vec![0f32; width];
        for t in &targets {
            for (m, v) in mean.iter_mut().zip(t.iter()) {
                *m += v / targets.len() as f32;
            }
        }
        let (cam_w, cam_h) = (
            f64::from(data.info.camera_width),
            f64::from(data.info.camera_height),
        );
        let (mae, distance) = errors_px(&predictions, &targets, cam_w, cam_h);
        let (mean_mae, _) = errors_px(&vec![mean; targets.len()], &targets, cam_w, cam_h);
        ctx.put_output_json(
            "cell",
            &serde_json::json!({
                "mae_px": mae,
                "mean_distance_px": distance,
                "relative_percent": 100.0 * mae / cam_w,
                "mean_predictor_mae_px": mean_mae,
                "frames": data.len(),
                "episodes": data.info.episode_ids.len(),
            }),
        )?;
        Ok(())
    }
}
