//! The trials of `eval.closed_loop`: recorded ones read from the `trials` input, or simulated
//! ones run on the robot and camera inputs with the policy the parameters name.

use super::params::{ClosedLoopParams, PolicyKind, eval_params};
use crate::engine::op::OpError;
use crate::engine::run_context::RunContext;
use crate::ops::model_tree::{read_model, stats_or};
use crate::policy::TrainedPolicy;
use crate::world::arm::ArmKinematics;
use crate::world::evaluate::{EvalResult, Policy, ScriptedPolicy, ZeroPolicy, evaluate};
use crate::world::recorded_trials::RecordedTrials;
use crate::world::urdf_arm::UrdfArm;
use std::sync::Arc;

pub(super) fn recorded(
    params: &ClosedLoopParams,
    ctx: &RunContext<'_>,
) -> Result<EvalResult, OpError> {
    let text = String::from_utf8(ctx.input_bytes("trials")?)
        .map_err(|_| OpError::new("input `trials` is not UTF-8 text"))?;
    let name = if text.trim_start().starts_with('{') {
        "input `trials` (JSON)"
    } else {
        "input `trials` (TOML)"
    };
    let file_name = if name.contains("JSON") {
        "trials.json"
    } else {
        "trials.toml"
    };
    let trials = RecordedTrials::parse(&text, file_name)
        .map_err(|e| OpError::new(format!("{name}: {e}")))?;
    if trials.task != params.task {
        return Err(OpError::new(format!(
            "input `trials` records task `{}` but this node evaluates `{}`",
            trials.task, params.task
        ))
        .with_hint("connect the recorded trials of this task"));
    }
    Ok(trials.to_result())
}

pub(super) fn simulated(
    params: &ClosedLoopParams,
    ctx: &RunContext<'_>,
) -> Result<EvalResult, OpError> {
    let urdf = String::from_utf8(ctx.input_bytes("robot")?)
        .map_err(|_| OpError::new("input `robot` is not a UTF-8 URDF"))?;
    let rest = params
        .rest_posture_rad
        .clone()
        .unwrap_or_else(|| crate::robot::FRANKA_READY_POSE.to_vec());
    let arm: Arc<dyn ArmKinematics> = Arc::new(
        UrdfArm::from_urdf(&urdf, &params.tcp_link, &rest)
            .map_err(|e| OpError::new(format!("input `robot`: {e}")))?,
    );
    let camera_text = String::from_utf8(ctx.input_bytes("camera")?)
        .map_err(|_| OpError::new("input `camera` is not a UTF-8 camera file"))?;
    let camera = crate::camera::Camera::from_toml_str(&camera_text, "input `camera`")
        .map_err(|e| OpError::new(e.to_string()))?;
    let eval = eval_params(params);
    let mut policy: Box<dyn Policy> = match params.policy_kind {
        PolicyKind::Trained => {
            let (model, tree_stats) = read_model(ctx, "policy")?;
            let stats = stats_or(ctx, tree_stats, "input `policy`")?;
            let name = params.method.clone().unwrap_or_else(|| "trained".into());
            Box::new(TrainedPolicy::new(name, model, stats))
        }
        PolicyKind::Scripted => Box::new(ScriptedPolicy::new(params.operator.clone())),
        PolicyKind::Zero => Box::new(ZeroPolicy),
        PolicyKind::Recorded => return recorded(params, ctx),
    };
    policy = eval.protocol.wrap(policy);
    let mut result = evaluate(policy.as_mut(), &arm, &camera, params.task, &eval)
        .map_err(|e| OpError::new(e.to_string()))?;
    if let Some(method) = &params.method {
        result.method = method.clone();
    }
    ctx.progress(result.trials as u64, result.trials as u64, "trials");
    Ok(result)
}
