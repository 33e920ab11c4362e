//! `train.stage2`: GRA Stage 2: the action head φ_a added and the policy trained on real frames
//! with L = L_act (L1 on normalized chunks) + λ·L_2D^r (the spatial representation anchor),
//! LoRA on φ_v and the LM, h_2D continuing from `init`. The ablations are parameters: w/o Stage 1 = `init` from train.pretrain;
//! w/o anchor = `anchor_weight = 0`; w/o geometric path = `aux_target = "delta_actions"`
//! (h_2D anchored to the recorded delta actions, after a Stage 1 with the same target).

use super::{TRAINING_DETERMINISM, located};
use crate::engine::op::{Determinism, OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::ops::model_tree::{
    forward_progress, loss_summary, put_model, read_dataset, read_model, stats_or,
};
use crate::policy::{
    AuxTarget, SampleOptions, Stage2Config, TrainConfig, policy_dataset, renormalize_actions,
    stage2,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Stage2Params {
    /// The schedule: `steps` (default 300; paper: 10 K), `batch_size` (16), `seed` (0),
    /// `optimizer` (the paper's AdamW, lr 5e-4, wd 0.01, cosine with warm-up), `augment`.
    #[serde(default)]
    pub train: TrainConfig,
    /// λ, the weight of the anchor L_2D^r (required; the paper's 0.5 is `paper.anchor_weight`
    /// in recipes/paper.toml); 0 is the no-anchor ablation.
    pub anchor_weight: f64,
    /// What the anchor regresses on real frames: `waypoints` (y^r, default) or
    /// `delta_actions` (the no-geometric-path ablation: the first K recorded deltas).
    #[serde(default)]
    pub aux_target: AuxTarget,
}

impl Stage2Params {
    fn config(&self) -> Stage2Config {
        Stage2Config {
            train: self.train.clone(),
            anchor_weight: self.anchor_weight,
        }
    }
}

pub struct Stage2;

impl TypedOp for Stage2 {
    type Params = Stage2Params;
    const NAME: &'static str = "train.stage2";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "GRA Stage 2: L_act + λ·L_2D^r on real frames, h_2D from Stage 1 (output `model`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &Stage2Params) -> Resources {
        Resources::training()
    }

    fn signature(_params: &Stage2Params) -> Signature {
        Signature::new(&["init", "real"], &["model", "losses"])
            .with_optional(&["stats"])
            .trees(&["model"])
            .files(&[("losses", "json")])
    }

    fn determinism(_params: &Stage2Params) -> Determinism {
        TRAINING_DETERMINISM
    }

    fn check(
        params: &Stage2Params,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        params.config().validate().map_err(|e| {
            let error = located(e);
            match error.path.len() {
                1 => error.with_hint("the paper's λ is 0.5; 0 is the no-anchor ablation"),
                _ => error,
            }
        })?;
        Ok(serde_json::Value::Null)
    }

    fn run(params: &Stage2Params, ctx: &mut RunContext<'_>) -> Result<(), OpError> {
        let (init, _) = read_model(ctx, "init")?;
        let mut real = read_dataset(ctx, "real")?;
        let stats = stats_or(ctx, real.info.action_stats.clone(), "input `real`")?;
        renormalize_actions(&mut real, &stats);
        let anchored = params.anchor_weight > 0.0;
        let width = params.aux_target.width(real.info.horizon);
        if anchored && init.config().aux_output_dim != width {
            return Err(OpError::new(format!(
                "input `init`: h_2D has {} outputs but aux_target `{}` needs {width}",
                init.config().aux_output_dim,
                serde_json::to_value(params.aux_target)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default(),
            ))
            .with_hint("train Stage 1 with the same aux_target, or set anchor_weight = 0"));
        }
        let options = SampleOptions {
            image_width_px: init.config().image_width_px,
            image_height_px: init.config().image_height_px,
            aux_target: anchored.then_some(params.aux_target),
            actions: true,
        };
        let samples = policy_dataset(&real, "real", &options)?;
        ctx.log(format!(
            "{} real frames, λ = {}",
            samples.len(),
            params.anchor_weight
        ));
        let config = params.config();
        let lease = ctx.core_lease();
        let threads = |wanted| lease.renew(wanted);
        let (model, report) = {
            let mut progress = forward_progress(ctx);
            stage2(&init, &samples, &config, &mut progress, &threads)?
        };
        let summary = loss_summary(Self::NAME, &report);
        put_model(ctx, "model", &model, Some(&stats), &summary)?;
        ctx.put_output_json("losses", &summary)?;
        Ok(())
    }
}
