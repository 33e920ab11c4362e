//! `diag.spatial_probe`: the spatial-readout probe: a probe fitted on the frozen mean-pooled
//! tokens of the model's φ_v to the current EE pixel of held-out real frames, over five
//! episode-level splits. Output `cell`: L1 in normalized image coordinates (mean ± std over the
//! splits, the paper's unit), the same in pixels of the native camera, and the percentage of
//! validation frames within `threshold_px` (10) pixels at the native resolution.

use super::{PROBE_DETERMINISM, SplitConfig, mean_std, pick};
use crate::engine::op::{Determinism, OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::ops::model_tree::{read_dataset, read_model};
use crate::policy::{
    FeatureSource, ProbeConfig, fraction_within_px, row_ee_normalized, row_image, train_probe,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SpatialProbeParams {
    /// The episode-level splits (default: five, a fifth of the episodes held out each).
    #[serde(default)]
    pub splits: SplitConfig,
    /// Which frozen tokens: `backbone` (φ_v, default) or `projected`.
    #[serde(default)]
    pub features: FeatureSource,
    /// The probe (default: the appendix's, 500 steps; paper: 5 K).
    #[serde(default)]
    pub probe: ProbeConfig,
    /// Hit radius in native camera pixels. Default 10.
    #[serde(default = "default_threshold")]
    pub threshold_px: f64,
}

fn default_threshold() -> f64 {
    10.0
}

pub struct SpatialProbe;

impl TypedOp for SpatialProbe {
    type Params = SpatialProbeParams;
    const NAME: &'static str = "diag.spatial_probe";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "frozen-token probe → current EE pixel: L1 mean ± std, % within 10 px (output `cell`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &SpatialProbeParams) -> Resources {
        Resources::training()
    }

    fn signature(_params: &SpatialProbeParams) -> Signature {
        Signature::new(&["model", "dataset"], &["cell"]).files(&[("cell", "json")])
    }

    fn determinism(_params: &SpatialProbeParams) -> Determinism {
        PROBE_DETERMINISM
    }

    fn check(
        params: &SpatialProbeParams,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        params.splits.validate(&params.probe)?;
        if params.threshold_px.is_nan() || params.threshold_px <= 0.0 {
            return Err(ParamsError::at("threshold_px", "must be positive"));
        }
        Ok(serde_json::Value::Null)
    }

    fn run(params: &SpatialProbeParams, ctx: &mut RunContext<'_>) -> Result<(), OpError> {
        let (model, _) = read_model(ctx, "model")?;
        let data = read_dataset(ctx, "dataset")?;
        let (w, h) = (
            model.config().image_width_px,
            model.config().image_height_px,
        );
        let images: Vec<_> = (0..data.len()).map(|i| row_image(&data, i, w, h)).collect();
        let features = model.features(&images.iter().collect::<Vec<_>>(), params.features)?;
        let targets: Vec<Vec<f32>> = (0..data.len())
            .map(|i| row_ee_normalized(&data, i).to_vec())
            .collect();
        let (cam_w, cam_h) = (
            f64::from(data.info.camera_width),
            f64::from(data.info.camera_height),
        );
        let (mut l1, mut l1_px, mut within) = (Vec::new(), Vec::new(), Vec::new());
        for s in 0..params.splits.count {
            let (train, val, probe) = params.splits.split(&data, s, &params.probe)?;
            let val_y = pick(&targets, &val);
            let result = train_probe(
                &pick(&features, &train),
                &pick(&targets, &train),
                &pick(&features, &val),
                &val_y,
                &probe,
            )?;
            let px: f64 = result
                .predictions
                .iter()
                .zip(&val_y)
                .map(|(p, t)| {
                    (f64::from(p[0] - t[0]).abs() * cam_w + f64::from(p[1] - t[1]).abs() * cam_h)
                        / 2.0
                })
                .sum::<f64>()
                / val_y.len().max(1) as f64;
            l1.push(result.l1);
            l1_px.push(px);
            within.push(
                100.0
                    * fraction_within_px(
                        &result.predictions,
                        &val_y,
                        cam_w,
                        cam_h,
                        params.threshold_px,
                    ),
            );
            ctx.progress(
                (s + 1) as u64,
                params.splits.count as u64,
                format!("split {} L1 {:.4}", s + 1, result.l1),
            );
        }
        let (l1_mean, l1_std) = mean_std(&l1);
        let (px_mean, px_std) = mean_std(&l1_px);
        let (within_mean, within_std) = mean_std(&within);
        ctx.put_output_json(
            "cell",
            &serde_json::json!({
                "l1_mean": l1_mean,
                "l1_std": l1_std,
                "l1_px_mean": px_mean,
                "l1_px_std": px_std,
                "within_px_percent_mean": within_mean,
                "within_px_percent_std": within_std,
                "threshold_px": params.threshold_px,
                "splits": params.splits.count,
                "frames": data.len(),
            }),
        )?;
        Ok(())
    }
}
