//! `diag.teacher_forcing`: the teacher-forced per-step action error on held-out real episodes:
//! for every frame the policy predicts its chunk from the ground-truth observation, and the
//! first action (the one receding-horizon control executes) and the whole chunk are compared
//! with the recorded ones after un-normalizing: position error in mm, total L1 over 7 DoF.
//! Output `cell`.

use crate::engine::op::{Determinism, OpError, ParamsError, PrepareContext, Signature, TypedOp};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::episode::ActionStats;
use crate::ops::model_tree::{read_dataset, read_model, stats_or};
use crate::policy::{
    ActionBounds, SampleOptions, policy_dataset, renormalize_actions, teacher_forced_error,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TeacherForcingParams {
    /// Metres per unit of the translation dimensions. Default 1 (actions in metres).
    #[serde(default = "default_unit")]
    pub position_unit_m: f64,
}

fn default_unit() -> f64 {
    1.0
}

/// bounds_q99 bounds of the statistics; a dimension outside the mask (an absolute gripper)
/// passes through: q01 = −1, q99 = 1 un-normalizes to itself within 1e-8.
fn bounds(stats: &ActionStats) -> ActionBounds {
    let mut b = ActionBounds {
        q01: std::array::from_fn(|d| stats.q01[d] as f32),
        q99: std::array::from_fn(|d| stats.q99[d] as f32),
    };
    for d in 0..7 {
        if !stats.mask[d] {
            (b.q01[d], b.q99[d]) = (-1.0, 1.0);
        } else if stats.min[d] == stats.max[d] {
            (b.q01[d], b.q99[d]) = (stats.min[d] as f32, stats.min[d] as f32);
        }
    }
    b
}

pub struct TeacherForcing;

impl TypedOp for TeacherForcing {
    type Params = TeacherForcingParams;
    const NAME: &'static str = "diag.teacher_forcing";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "teacher-forced per-step action error on held-out real frames: mm and 7-DoF L1 (`cell`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &TeacherForcingParams) -> Resources {
        Resources::training()
    }

    fn signature(_params: &TeacherForcingParams) -> Signature {
        Signature::new(&["model", "dataset"], &["cell"])
            .with_optional(&["stats"])
            .files(&[("cell", "json")])
    }

    fn determinism(_params: &TeacherForcingParams) -> Determinism {
        // Inference only: bitwise on one machine; small float differences across CPUs.
        Determinism::MetricStable {
            abs: 1e-3,
            rel: 1e-3,
        }
    }

    fn check(
        params: &TeacherForcingParams,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        if params.position_unit_m.is_nan() || params.position_unit_m <= 0.0 {
            return Err(ParamsError::at("position_unit_m", "must be positive"));
        }
        Ok(serde_json::Value::Null)
    }

    fn run(params: &TeacherForcingParams, ctx: &mut RunContext<'_>) -> Result<(), OpError> {
        let (model, tree_stats) = read_model(ctx, "model")?;
        let mut data = read_dataset(ctx, "dataset")?;
        let stats = stats_or(
            ctx,
            tree_stats.or(data.info.action_stats.clone()),
            "input `model`",
        )?;
        renormalize_actions(&mut data, &stats);
        let options = SampleOptions {
            image_width_px: model.config().image_width_px,
            image_height_px: model.config().image_height_px,
            aux_target: None,
            actions: true,
        };
        let samples = policy_dataset(&data, "dataset", &options)?;
        let report =
            teacher_forced_error(&model, &samples, &bounds(&stats), params.position_unit_m)?;
        ctx.put_output_json("cell", &report)?;
        Ok(())
    }
}
