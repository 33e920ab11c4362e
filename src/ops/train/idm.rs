//! `train.idm`: the DreamGen-style inverse-dynamics model: the frozen encoder of `init` (its
//! mean-pooled φ_v tokens) and a 4-layer GELU MLP on two consecutive real frames → the
//! normalized 7-dim action between them, trained with an 80/20 episode-level split (AdamW 1e-3,
//! batch 64, 30 epochs by default, the paper's). Outputs the IDM tree and its validation report.

use super::{TRAINING_DETERMINISM, at_field};
use crate::engine::op::{Determinism, OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::ops::idm_tree::put_idm;
use crate::ops::model_tree::{forward_progress, loss_summary, read_dataset, read_model};
use crate::policy::{IdmConfig, idm_episodes, train_idm};

pub struct Idm;

impl TypedOp for Idm {
    type Params = IdmConfig;
    const NAME: &'static str = "train.idm";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "DreamGen-style IDM: frozen encoder + MLP on frame pairs → action (outputs `idm`, `report`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &IdmConfig) -> Resources {
        Resources::training()
    }

    fn signature(_params: &IdmConfig) -> Signature {
        Signature::new(&["init", "real"], &["idm", "report"])
            .trees(&["idm"])
            .files(&[("report", "json")])
    }

    fn determinism(_params: &IdmConfig) -> Determinism {
        TRAINING_DETERMINISM
    }

    fn check(
        params: &IdmConfig,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        params.validate().map_err(at_field)?;
        Ok(serde_json::Value::Null)
    }

    fn run(params: &IdmConfig, ctx: &mut RunContext<'_>) -> Result<(), OpError> {
        let (encoder, _) = read_model(ctx, "init")?;
        let real = read_dataset(ctx, "real")?;
        let stats = real.info.action_stats.clone().ok_or_else(|| {
            OpError::new("input `real` has no action statistics")
                .with_hint("connect the `dataset` output of data.real_dataset")
        })?;
        let config = encoder.config();
        let episodes = idm_episodes(&real, config.image_width_px, config.image_height_px)?;
        ctx.log(format!(
            "{} runs of consecutive real frames",
            episodes.len()
        ));
        let (idm, report) = {
            let mut progress = forward_progress(ctx);
            train_idm(&encoder, &episodes, params, &mut progress)?
        };
        let summary = serde_json::json!({
            "losses": loss_summary(Self::NAME, &report.train),
            "validation_episodes": report.validation_episodes,
            "validation_l1": report.validation_l1,
            "validation_l1_of_mean": report.validation_l1_of_mean,
        });
        put_idm(ctx, "idm", &idm, &stats, &summary)?;
        ctx.put_output_json("report", &summary)?;
        Ok(())
    }
}
