//! `train.stage1`: GRA Stage 1: LoRA on φ_v, the projector and the full h_2D trained on the
//! generated frames of `syn` with the waypoint loss L_2D^s = ‖h_2D(φ_v(I^s)) − y^s‖². With
//! `aux_target = "delta_actions"` (the no-geometric-path ablation) h_2D is re-initialised
//! at the width K × 7 and regresses the retargeted delta actions of the same frames instead.
//! `syn` may also be a real dataset (`data.real_dataset`: its frames with y^r, on the same
//! clock and from the same waypoint function as y^s): Stage 1 on real frames, a mechanism
//! variant beyond the paper (recipes/mechanism/stage1_real.toml).

use super::{TRAINING_DETERMINISM, located};
use crate::engine::op::{Determinism, OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::ops::model_tree::{
    forward_progress, loss_summary, put_model, read_dataset, read_model, read_stats,
};
use crate::policy::{
    AuxTarget, SampleOptions, TrainConfig, policy_dataset, renormalize_actions, stage1,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Stage1Params {
    /// The schedule: `steps` (default 300; paper: 5 K), `batch_size` (16), `seed` (0),
    /// `optimizer` (the paper's AdamW, lr 5e-4, wd 0.01, cosine with warm-up), `augment`.
    #[serde(default)]
    pub train: TrainConfig,
    /// What h_2D regresses: `waypoints` (GRA, default) or `delta_actions` (the
    /// no-geometric-path ablation; `syn` must carry retargeted pseudo-actions).
    #[serde(default)]
    pub aux_target: AuxTarget,
    /// Seed of a re-initialised h_2D when its width must change. Default 0.
    #[serde(default)]
    pub aux_head_seed: u64,
}

pub struct Stage1;

impl TypedOp for Stage1 {
    type Params = Stage1Params;
    const NAME: &'static str = "train.stage1";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "GRA Stage 1: φ_v LoRA + h_2D on generated frames, L2 waypoint loss (output `model`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &Stage1Params) -> Resources {
        Resources::training()
    }

    fn signature(_params: &Stage1Params) -> Signature {
        Signature::new(&["init", "syn"], &["model", "losses"])
            .with_optional(&["stats"])
            .trees(&["model"])
            .files(&[("losses", "json")])
    }

    fn determinism(_params: &Stage1Params) -> Determinism {
        TRAINING_DETERMINISM
    }

    fn check(
        params: &Stage1Params,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        params.train.validate().map_err(located)?;
        Ok(serde_json::Value::Null)
    }

    fn run(params: &Stage1Params, ctx: &mut RunContext<'_>) -> Result<(), OpError> {
        let (mut init, init_stats) = read_model(ctx, "init")?;
        let mut syn = read_dataset(ctx, "syn")?;
        if params.aux_target == AuxTarget::DeltaActions && ctx.has_input("stats") {
            // Express the retargeted deltas in the real data's normalized units, the units
            // Stage 2's delta-action anchor uses.
            renormalize_actions(&mut syn, &read_stats(ctx, "stats")?);
        }
        let width = params.aux_target.width(syn.info.horizon);
        if init.config().aux_output_dim != width {
            ctx.log(format!(
                "h_2D re-initialised: {} → {width} outputs for {:?}",
                init.config().aux_output_dim,
                params.aux_target
            ));
            init.reset_aux_head(width, params.aux_head_seed)?;
        }
        let options = SampleOptions {
            image_width_px: init.config().image_width_px,
            image_height_px: init.config().image_height_px,
            aux_target: Some(params.aux_target),
            actions: false,
        };
        let samples = policy_dataset(&syn, "syn", &options)?;
        ctx.log(format!("{} synthetic frames", samples.len()));
        let lease = ctx.core_lease();
        let threads = |wanted| lease.renew(wanted);
        let (model, report) = {
            let mut progress = forward_progress(ctx);
            stage1(&init, &samples, &params.train, &mut progress, &threads)?
        };
        let summary = loss_summary(Self::NAME, &report);
        put_model(ctx, "model", &model, init_stats.as_ref(), &summary)?;
        ctx.put_output_json("losses", &summary)?;
        Ok(())
    }
}
