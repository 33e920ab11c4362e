//! `world.teleop`: the scripted operator records N teleop episodes of a task in the simulated
//! tabletop (D_real), written as MCAP files in the episode layout (`docs/formats.md` §1, §5).

use crate::artifact_formats::episode_tree::write_episode_file;
use crate::artifact_formats::sources::{arm_from_urdf, camera_from_bytes, robot_from_bytes};
use crate::engine::op::{OpError, ParamsError, PrepareContext, Producer, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::episode::WriterOptions;
use crate::ops::plan_checks;
use crate::world::arm::ArmKinematics;
use crate::world::operator::OperatorParams;
use crate::world::render::Renderer;
use crate::world::scene::SceneParams;
use crate::world::tabletop::ControllerParams;
use crate::world::task::Task;
use crate::world::teleop::{TeleopParams, record_episode};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// `cube_pad`, `cup_coaster` or `mango_plate`.
    pub task: Task,
    /// Episodes to record (the paper's N_real = 25; record 100 once and take the first 25 in
    /// `data.real_dataset` so both sizes share the episodes).
    #[serde(default = "default_episodes")]
    pub episodes: usize,
    /// Seed of the scenes and the operator's variation.
    #[serde(default)]
    pub seed: u64,
    /// Recorded image size in pixels (default 64×64; the D435's is 640×480).
    #[serde(default = "default_side")]
    pub image_width: u32,
    #[serde(default = "default_side")]
    pub image_height: u32,
    /// An episode is cut after this many steps (default 300 = 30 s at 10 Hz).
    #[serde(default = "default_max_steps")]
    pub max_steps: usize,
    /// The operator's human-like variation: speed, hesitation, overshoot, grasp timing.
    #[serde(default)]
    pub operator: OperatorParams,
    /// Workspace of the seeded initial poses.
    #[serde(default)]
    pub scene: SceneParams,
    /// The 10 Hz delta-EE controller.
    #[serde(default)]
    pub controller: ControllerParams,
    /// End-effector link of the URDF (default: its `*tcp` link).
    #[serde(default)]
    pub tip_link: Option<String>,
    /// How the MCAP files are written (compression, chunking, PNG effort).
    #[serde(default)]
    pub writer: WriterOptions,
}

fn default_episodes() -> usize {
    25
}
fn default_side() -> u32 {
    64
}
fn default_max_steps() -> usize {
    300
}

pub struct Teleop;

impl TypedOp for Teleop {
    type Params = Params;
    const NAME: &'static str = "world.teleop";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "scripted teleop episodes of a task as MCAP files (output `episodes`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(_params: &Params) -> Signature {
        Signature::new(&["robot", "camera"], &["episodes"]).trees(&["episodes"])
    }

    fn output_items(params: &Params) -> BTreeMap<String, usize> {
        BTreeMap::from([("episodes".to_string(), params.episodes)])
    }

    const CHECKS_INPUTS: bool = true;

    fn check_inputs(
        params: &Params,
        inputs: &BTreeMap<String, Producer<'_>>,
    ) -> Result<(), ParamsError> {
        match plan_checks::source_robot("robot", inputs) {
            Some(robot) => {
                let robot = robot?;
                let tip = params
                    .tip_link
                    .as_deref()
                    .unwrap_or_else(|| robot.default_tip_link());
                plan_checks::check_chain(&robot, tip, "tip_link", None)
            }
            None => Ok(()),
        }
    }

    fn check(params: &Params, _context: &PrepareContext) -> Result<serde_json::Value, ParamsError> {
        if params.episodes == 0 {
            return Err(ParamsError::at("episodes", "must be at least 1"));
        }
        if params.image_width == 0 || params.image_height == 0 {
            return Err(ParamsError::at("image_width", "the image must have pixels")
                .with_hint("64×64 is the mini VLA's input; 640×480 the D435's"));
        }
        (params.operator.validate()).map_err(|e| super::params_error(e, "operator"))?;
        (params.scene.validate()).map_err(|e| super::params_error(e, "scene"))?;
        Ok(serde_json::Value::Null)
    }

    fn run(params: &Params, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let (urdf, robot) = robot_from_bytes(&context.input_bytes("robot")?, "robot")?;
        let camera = camera_from_bytes(&context.input_bytes("camera")?, "camera")?;
        let arm: Arc<dyn ArmKinematics> = Arc::new(arm_from_urdf(
            &urdf,
            &robot,
            params.tip_link.as_deref(),
            "robot",
        )?);
        let teleop = TeleopParams {
            episodes: params.episodes,
            seed: params.seed,
            image_width: params.image_width,
            image_height: params.image_height,
            max_steps: params.max_steps,
            operator: params.operator.clone(),
            scene: params.scene.clone(),
            controller: params.controller.clone(),
        };
        let out = context.work_dir().join("episodes");
        std::fs::create_dir_all(&out)?;
        let mut renderer = Renderer::new();
        let mut succeeded = 0;
        for index in 0..params.episodes {
            let episode = record_episode(
                &arm,
                &camera,
                Some(&urdf),
                params.task,
                index,
                &teleop,
                &mut renderer,
            )?;
            succeeded += episode.meta.success as usize;
            write_episode_file(&out, index, &episode, &params.writer)?;
            context.progress(index as u64 + 1, params.episodes as u64, "episodes");
        }
        context.log(format!(
            "{} episodes of {}, {succeeded} successful",
            params.episodes, params.task
        ));
        context.put_output_dir("episodes", &out)?;
        Ok(())
    }
}
