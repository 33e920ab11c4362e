//! The parameters of `eval.closed_loop` and the domain's evaluation protocol they give.

use crate::world::evaluate::EvalParams;
use crate::world::operator::OperatorParams;
use crate::world::protocol::Protocol;
use crate::world::scene::SceneParams;
use crate::world::task::Task;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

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
    /// Actions of each chunk executed open loop before the next query (1: the paper's receding
    /// horizon). With `temporal_ensemble`, the execution protocol ([`Protocol`], its one
    /// definition), which the recipe states (`recipes/base.toml`'s `protocol`): the op has no
    /// default of its own. Required for a trained policy; the scripted and zero policies return
    /// one action per query and recorded trials ran elsewhere, so for them it changes nothing
    /// and may be left out.
    #[serde(default)]
    pub actions_per_query: Option<usize>,
    /// Execute the mean of what the last N chunks predicted for each step (ACT's temporal
    /// ensembling): 0 = off (the paper's), N ≥ 2 needs one action per query, 1 is refused.
    /// Required with `actions_per_query`.
    #[serde(default)]
    pub temporal_ensemble: Option<usize>,
}

impl ClosedLoopParams {
    /// The execution protocol these fields state, or where one is missing, the field and the
    /// fix. A policy that is not trained runs under the paper's when none is stated.
    pub fn protocol(&self) -> Result<Protocol, (&'static str, String)> {
        match (self.actions_per_query, self.temporal_ensemble) {
            (Some(actions_per_query), Some(temporal_ensemble)) => Ok(Protocol {
                actions_per_query,
                temporal_ensemble,
            }),
            (None, None) if self.policy_kind != PolicyKind::Trained => Ok(Protocol::PAPER),
            (missing_actions, _) => {
                let field = if missing_actions.is_none() {
                    "actions_per_query"
                } else {
                    "temporal_ensemble"
                };
                Err((
                    field,
                    "the evaluation of a trained policy states its execution protocol: set \
                     `actions_per_query` and `temporal_ensemble` (1 and 0 are the paper's; the \
                     shipped recipes take them from `protocol` in recipes/base.toml)"
                        .to_string(),
                ))
            }
        }
    }
}

/// The domain's protocol of these parameters (`check` has refused a missing protocol).
pub(super) fn eval_params(params: &ClosedLoopParams) -> EvalParams {
    let mut eval = EvalParams {
        trials: params.n_trials,
        seed: params.seed,
        timeout_s: params.timeout_s,
        image_width: params.image_width,
        image_height: params.image_height,
        scene: params.scene.clone(),
        protocol: params.protocol().unwrap_or_default(),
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
