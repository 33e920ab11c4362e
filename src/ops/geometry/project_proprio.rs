//! `geometry.project_proprio`: the recorded end-effector poses of teleop episodes projected
//! through the calibrated camera → waypoint targets y^r, one record per episode in the same
//! waypoint tree format as y^s (`docs/formats.md` §7).

use crate::artifact_formats::episode_tree::read_episode_tree;
use crate::artifact_formats::sources::camera_from_bytes;
use crate::artifact_formats::waypoint_tree::{WaypointRecord, write_waypoint_record};
use crate::engine::op::{OpError, ParamsError, PrepareContext, Producer, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::episode::ReadOptions;
use crate::geometry::waypoints_from_poses;
use nalgebra::Isometry3;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Waypoint horizon K (default 8, the paper's).
    #[serde(default = "default_horizon")]
    pub horizon: usize,
    /// Use the first N episodes (by file name); `null` = all.
    #[serde(default)]
    pub n_real: Option<usize>,
    /// How the MCAP files are read.
    #[serde(default)]
    pub read: ReadOptions,
}

fn default_horizon() -> usize {
    8
}

pub struct ProjectProprio;

impl TypedOp for ProjectProprio {
    type Params = Params;
    const NAME: &'static str = "geometry.project_proprio";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "teleop episodes + camera → waypoints y^r (`waypoints`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(_params: &Params) -> Signature {
        Signature::new(&["episodes", "camera"], &["waypoints"])
    }

    const CHECKS_INPUTS: bool = true;

    fn check_inputs(
        params: &Params,
        inputs: &BTreeMap<String, Producer<'_>>,
    ) -> Result<(), ParamsError> {
        crate::ops::plan_checks::at_most_recorded(params.n_real, "n_real", "episodes", inputs)
    }

    fn check(params: &Params, _context: &PrepareContext) -> Result<serde_json::Value, ParamsError> {
        if params.horizon == 0 {
            return Err(ParamsError::at("horizon", "K must be at least 1"));
        }
        if params.n_real == Some(0) {
            return Err(ParamsError::at("n_real", "must be at least 1"));
        }
        Ok(serde_json::Value::Null)
    }

    fn run(params: &Params, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let camera = camera_from_bytes(&context.input_bytes("camera")?, "camera")?;
        let dir = context.work_dir().join("episodes");
        context.materialize_input("episodes", &dir)?;
        let episodes = read_episode_tree(&dir, &params.read, params.n_real)
            .map_err(|e| e.within(&dir, "episodes"))?;
        let out = context.work_dir().join("waypoints");
        std::fs::create_dir_all(&out)?;
        let mut invalid = 0;
        for episode in &episodes {
            let poses: Vec<Isometry3<f64>> = episode.steps.iter().map(|s| s.ee_pose).collect();
            let widths = episode.steps.iter().map(|s| s.gripper_width_m).collect();
            let waypoints = waypoints_from_poses(&poses, &camera, params.horizon)?;
            invalid += waypoints.valid.iter().filter(|v| !**v).count();
            let record =
                WaypointRecord::new(&episode.meta.episode_id, waypoints, &poses, widths, &camera);
            write_waypoint_record(&out, &record)?;
        }
        context.log(format!(
            "{} episodes projected, {invalid} frames with a waypoint behind the camera",
            episodes.len()
        ));
        context.put_output_dir("waypoints", &out)?;
        Ok(())
    }
}
