//! `diag.preservation_gap`: the information preservation gap of a backbone: probes on its
//! frozen mean-pooled tokens predict a target on held-out real frames, fitted either on real
//! frames (R→R) or on generated frames (S→R); errors are σ-normalized L1 (per-dimension MAE over
//! the validation targets' σ, averaged), over five episode-level splits of the real data. The
//! gap S→R − R→R is small for what the generator preserves (waypoints) and large for what it
//! does not (Δactions). Output `cell`.

use super::{PROBE_DETERMINISM, SplitConfig, mean_std, pick};
use crate::engine::op::{Determinism, OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::episode::TrainingDataset;
use crate::ops::model_tree::{read_dataset, read_model};
use crate::policy::{
    FeatureSource, PolicyModel, ProbeConfig, renormalize_actions, row_image, train_probe,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// What the probes predict.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ProbeTarget {
    /// The K future waypoints (2K normalized coordinates).
    Waypoints,
    /// The 7-dim normalized delta action at the frame (the first of its chunk); `syn` must
    /// carry pseudo-actions.
    DeltaActions,
}

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PreservationGapParams {
    pub target: ProbeTarget,
    /// The episode-level splits (default: five, a fifth of the episodes held out each).
    #[serde(default)]
    pub splits: SplitConfig,
    /// Default `backbone`.
    #[serde(default)]
    pub features: FeatureSource,
    #[serde(default)]
    pub probe: ProbeConfig,
}

/// One row of values per dataset row.
type Rows = Vec<Vec<f32>>;

/// The frozen features and the probe targets of every row.
fn features_and_targets(
    model: &PolicyModel,
    data: &TrainingDataset,
    target: ProbeTarget,
    source: FeatureSource,
) -> Result<(Rows, Rows), OpError> {
    if target == ProbeTarget::DeltaActions && data.info.chunk_length == 0 {
        return Err(
            OpError::new("a dataset has no actions for the `delta_actions` target")
                .with_hint("connect a synthetic dataset with retargeted or IDM pseudo-actions"),
        );
    }
    let (w, h) = (
        model.config().image_width_px,
        model.config().image_height_px,
    );
    let images: Vec<_> = (0..data.len()).map(|i| row_image(data, i, w, h)).collect();
    let features = model.features(&images.iter().collect::<Vec<_>>(), source)?;
    let targets = (0..data.len())
        .map(|i| match target {
            ProbeTarget::Waypoints => data.sample_waypoints(i).to_vec(),
            ProbeTarget::DeltaActions => data.action_chunk(i)[..7].to_vec(),
        })
        .collect();
    Ok((features, targets))
}

pub struct PreservationGap;

impl TypedOp for PreservationGap {
    type Params = PreservationGapParams;
    const NAME: &'static str = "diag.preservation_gap";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "R→R vs S→R frozen-feature probes, σ-normalized L1 and their gap (output `cell`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &PreservationGapParams) -> Resources {
        Resources::training()
    }

    fn signature(_params: &PreservationGapParams) -> Signature {
        Signature::new(&["model", "real", "syn"], &["cell"]).files(&[("cell", "json")])
    }

    fn determinism(_params: &PreservationGapParams) -> Determinism {
        PROBE_DETERMINISM
    }

    fn check(
        params: &PreservationGapParams,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        params.splits.validate(&params.probe)?;
        Ok(serde_json::Value::Null)
    }

    fn run(params: &PreservationGapParams, ctx: &mut RunContext<'_>) -> Result<(), OpError> {
        let (model, _) = read_model(ctx, "model")?;
        let real = read_dataset(ctx, "real")?;
        let mut syn = read_dataset(ctx, "syn")?;
        if let Some(stats) = &real.info.action_stats {
            renormalize_actions(&mut syn, stats);
        }
        let (real_x, real_y) = features_and_targets(&model, &real, params.target, params.features)?;
        let (syn_x, syn_y) = features_and_targets(&model, &syn, params.target, params.features)?;
        let (mut rr, mut sr, mut gap) = (Vec::new(), Vec::new(), Vec::new());
        for s in 0..params.splits.count {
            let (train, val, probe) = params.splits.split(&real, s, &params.probe)?;
            let (val_x, val_y) = (pick(&real_x, &val), pick(&real_y, &val));
            let r = train_probe(
                &pick(&real_x, &train),
                &pick(&real_y, &train),
                &val_x,
                &val_y,
                &probe,
            )?;
            let g = train_probe(&syn_x, &syn_y, &val_x, &val_y, &probe)?;
            rr.push(r.sigma_normalized_l1);
            sr.push(g.sigma_normalized_l1);
            gap.push(g.sigma_normalized_l1 - r.sigma_normalized_l1);
            ctx.progress(
                (s + 1) as u64,
                params.splits.count as u64,
                format!("split {}", s + 1),
            );
        }
        let ((rr_mean, rr_std), (sr_mean, sr_std), (gap_mean, gap_std)) =
            (mean_std(&rr), mean_std(&sr), mean_std(&gap));
        ctx.put_output_json(
            "cell",
            &serde_json::json!({
                "r_to_r_mean": rr_mean,
                "r_to_r_std": rr_std,
                "s_to_r_mean": sr_mean,
                "s_to_r_std": sr_std,
                "gap_mean": gap_mean,
                "gap_std": gap_std,
                "splits": params.splits.count,
            }),
        )?;
        Ok(())
    }
}
