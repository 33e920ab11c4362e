//! `eval.closed_loop`: N trials of one policy on one task with the paper's protocol (receding
//! horizon at 10 Hz, 30 s timeout, seeded initial states shared by every method; chunk
//! execution and temporal ensembling are options, off by default), or recorded
//! real-robot trials read into the same result. Outputs `success` (the table cell,
//! `{"succ", "n", "rate", "approach_cm"?}`: the rate in percent, the mean closest approach to
//! the grasp point for simulated trials) and `trials` (the per-trial log: outcome, which names
//! the failure reason, steps, seed, closest approach).

use crate::engine::op::{
    Determinism, OpError, ParamsError, PrepareContext, Producer, Signature, TypedOp,
};
use crate::engine::resources::Resources;
use crate::engine::run_context::RunContext;
use crate::ops::model_tree::{read_model, stats_or};
use crate::policy::TrainedPolicy;
use crate::world::arm::ArmKinematics;
use crate::world::evaluate::{
    EvalParams, EvalResult, Policy, ScriptedPolicy, TemporalEnsemble, ZeroPolicy, evaluate,
};
use crate::world::operator::OperatorParams;
use crate::world::recorded_trials::RecordedTrials;
use crate::world::scene::SceneParams;
use crate::world::task::Task;
use crate::world::urdf_arm::UrdfArm;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

/// Where the actions come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PolicyKind {
    /// A trained model tree (input `policy`, optional `stats`).
    Trained,
    /// The scripted teleoperator (privileged state): the ceiling.
    Scripted,
    /// All-zero actions: the floor.
    Zero,
    /// Trials judged elsewhere (input `trials`, a recorded-trials TOML or JSON file).
    Recorded,
}

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ClosedLoopParams {
    pub task: Task,
    /// Default `trained`.
    #[serde(default = "default_kind")]
    pub policy_kind: PolicyKind,
    /// Trials. Default 30 (paper: 30).
    #[serde(default = "default_trials")]
    pub n_trials: usize,
    /// Seed of the shared initial states. Default 0.
    #[serde(default)]
    pub seed: u64,
    /// Trial length limit, seconds. Default 30 (paper).
    #[serde(default = "default_timeout")]
    pub timeout_s: f64,
    /// Control rate. Default 10 Hz (paper).
    #[serde(default = "default_hz")]
    pub control_hz: f64,
    /// Rendered camera frame size, pixels (the trained policy resizes it to its input like the
    /// dataset builders do; use the teleop recording size). Default 64×64.
    #[serde(default = "default_image")]
    pub image_width: u32,
    #[serde(default = "default_image")]
    pub image_height: u32,
    /// The TCP link of the robot's URDF. Default the FR3's `fr3_hand_tcp`.
    #[serde(default = "default_tcp")]
    pub tcp_link: String,
    /// Rest posture, one value per arm joint (default Franka's ready pose).
    #[serde(default)]
    pub rest_posture_rad: Option<Vec<f64>>,
    /// The method's name in the log (default: the policy kind).
    #[serde(default)]
    pub method: Option<String>,
    #[serde(default)]
    pub scene: SceneParams,
    /// The scripted operator's habits (`policy_kind = "scripted"`).
    #[serde(default)]
    pub operator: OperatorParams,
    /// Actions of each chunk executed open loop before the next query. Default 1, the paper's
    /// receding horizon; OFT executes whole chunks (8 actions) on LIBERO.
    #[serde(default = "default_actions_per_query")]
    pub actions_per_query: usize,
    /// Execute the mean of what the last N chunks predicted for each step (ACT's temporal
    /// ensembling, uniform weights) instead of the newest chunk's first action. Default 0 =
    /// off, the paper's protocol; 1 is the same as off. It executes one action per query.
    #[serde(default)]
    pub temporal_ensemble: usize,
}

fn default_actions_per_query() -> usize {
    EvalParams::default().actions_per_query
}

/// The domain's protocol of these parameters.
fn eval_params(params: &ClosedLoopParams) -> EvalParams {
    let mut eval = EvalParams {
        trials: params.n_trials,
        seed: params.seed,
        timeout_s: params.timeout_s,
        image_width: params.image_width,
        image_height: params.image_height,
        scene: params.scene.clone(),
        actions_per_query: params.actions_per_query,
        ..EvalParams::default()
    };
    eval.controller.control_hz = params.control_hz;
    eval
}

fn default_kind() -> PolicyKind {
    PolicyKind::Trained
}
fn default_trials() -> usize {
    30
}
fn default_timeout() -> f64 {
    EvalParams::default().timeout_s
}
fn default_hz() -> f64 {
    10.0
}
fn default_image() -> u32 {
    64
}
fn default_tcp() -> String {
    crate::robot::FR3_TCP_LINK.to_string()
}

/// The table cell.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SuccessCell {
    pub succ: usize,
    pub n: usize,
    /// Percent.
    pub rate: f64,
    /// Simulated trials: the mean closest approach of the TCP to the object's grasp point, cm
    /// (`world::EvalResult::mean_closest_approach_m`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub approach_cm: Option<f64>,
}

pub struct ClosedLoop;

impl TypedOp for ClosedLoop {
    type Params = ClosedLoopParams;
    const NAME: &'static str = "eval.closed_loop";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "closed-loop trials of a policy on a task (outputs `success` cell and `trials` log)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn resources(_params: &ClosedLoopParams) -> Resources {
        Resources::training()
    }

    fn signature(params: &ClosedLoopParams) -> Signature {
        let outputs = ["success", "trials"];
        let signature = match params.policy_kind {
            PolicyKind::Trained => {
                Signature::new(&["policy", "robot", "camera"], &outputs).with_optional(&["stats"])
            }
            PolicyKind::Scripted | PolicyKind::Zero => {
                Signature::new(&["robot", "camera"], &outputs)
            }
            PolicyKind::Recorded => {
                Signature::new(&["trials"], &outputs).with_optional(&["robot", "camera"])
            }
        };
        signature.files(&[("success", "json"), ("trials", "json")])
    }

    const CHECKS_INPUTS: bool = true;

    /// The TCP link and the rest posture against the URDF a `source` node feeds in.
    fn check_inputs(
        params: &ClosedLoopParams,
        inputs: &BTreeMap<String, Producer<'_>>,
    ) -> Result<(), ParamsError> {
        let Some(robot) = crate::ops::plan_checks::source_robot("robot", inputs) else {
            return Ok(());
        };
        let rest = params
            .rest_posture_rad
            .as_deref()
            .unwrap_or(&crate::robot::FRANKA_READY_POSE);
        crate::ops::plan_checks::check_chain(
            &*robot?,
            &params.tcp_link,
            "tcp_link",
            Some((rest, "rest_posture_rad")),
        )
    }

    fn determinism(params: &ClosedLoopParams) -> Determinism {
        match params.policy_kind {
            // One trial flips when float inference rounds differently on another CPU and a
            // rollout crosses a decision boundary: allow a trial plus 15 % of the successes.
            PolicyKind::Trained => Determinism::MetricStable {
                abs: 1.0,
                rel: 0.15,
            },
            _ => Determinism::Bitwise,
        }
    }

    fn check(
        params: &ClosedLoopParams,
        _context: &PrepareContext,
    ) -> Result<serde_json::Value, ParamsError> {
        if params.policy_kind != PolicyKind::Recorded && params.n_trials == 0 {
            return Err(ParamsError::at("n_trials", "must be at least 1"));
        }
        if params.actions_per_query > 1 && params.temporal_ensemble > 1 {
            return Err(ParamsError::at(
                "temporal_ensemble",
                "temporal ensembling executes one action per query",
            )
            .with_hint("set `actions_per_query = 1`, or `temporal_ensemble = 0`"));
        }
        if !(1.0..=1000.0).contains(&params.control_hz) {
            return Err(ParamsError::at("control_hz", "must be in [1, 1000]"));
        }
        // The protocol's numbers are the domain's to check (world::evaluate::EvalParams),
        // reported here at the field before anything runs.
        eval_params(params).validate().map_err(|e| {
            let field = match &e {
                crate::world::WorldError::InvalidParameter { name, .. } => name
                    .trim_start_matches("eval.")
                    .split('/')
                    .next()
                    .unwrap_or_default()
                    .to_string(),
                _ => String::new(),
            };
            ParamsError::at(&field, e.to_string())
        })?;
        params
            .scene
            .validate()
            .map_err(|e| ParamsError::at("scene", e.to_string()))?;
        Ok(serde_json::Value::Null)
    }

    fn run(params: &ClosedLoopParams, ctx: &mut RunContext<'_>) -> Result<(), OpError> {
        let result = if params.policy_kind == PolicyKind::Recorded {
            recorded(params, ctx)?
        } else {
            simulated(params, ctx)?
        };
        let cell = SuccessCell {
            succ: result.successes,
            n: result.trials,
            rate: 100.0 * result.success_rate,
            approach_cm: result.mean_closest_approach_m.map(|m| 100.0 * m),
        };
        ctx.log(format!(
            "{}: {}/{} on {}",
            result.method, cell.succ, cell.n, result.task
        ));
        ctx.put_output_json("success", &cell)?;
        ctx.put_output_json("trials", &result)?;
        Ok(())
    }
}

fn recorded(params: &ClosedLoopParams, ctx: &RunContext<'_>) -> Result<EvalResult, OpError> {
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

fn simulated(params: &ClosedLoopParams, ctx: &RunContext<'_>) -> Result<EvalResult, OpError> {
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
    if params.temporal_ensemble > 1 {
        policy = Box::new(TemporalEnsemble::new(policy, params.temporal_ensemble));
    }
    let mut result = evaluate(policy.as_mut(), &arm, &camera, params.task, &eval)
        .map_err(|e| OpError::new(e.to_string()))?;
    if let Some(method) = &params.method {
        result.method = method.clone();
    }
    ctx.progress(result.trials as u64, result.trials as u64, "trials");
    Ok(result)
}
