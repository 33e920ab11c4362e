//! `data.lerobot_export`: teleop episodes (an episode tree, as `data.real_dataset` reads them)
//! and the calibrated camera → a LeRobot v3.0 dataset tree (`dataset`), with the derived
//! waypoints y^r as the feature `observation.waypoints` (`docs/formats.md`, "LeRobot
//! datasets"). `gra-repro export TARGET NODE.dataset --to DIR` writes it out where LeRobot's
//! `LeRobotDataset(repo_id, root=DIR)` opens it; `data.lerobot_dataset` reads it back in.

use super::episode_inputs::{check_episode_inputs, read_input_episodes, recording_inputs};
use crate::artifact_formats::sources::camera_from_bytes;
use crate::engine::op::{OpError, ParamsError, PrepareContext, Producer, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::episode::dataset::lerobot::{ExportOptions, write_lerobot_dataset};
use crate::episode::{ReadOptions, ReadSetup};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Export the first N episodes (by file name); `null` = all of them.
    #[serde(default)]
    pub n_real: Option<usize>,
    /// Waypoint horizon K of `observation.waypoints` (default 8, the paper's).
    #[serde(default = "default_horizon")]
    pub horizon: usize,
    /// The camera name of the image feature `observation.images.<camera_name>` (default
    /// `third_person`).
    #[serde(default = "default_camera_name")]
    pub camera_name: String,
    /// `robot_type` of `meta/info.json` (default `franka_fr3`).
    #[serde(default = "default_robot_type")]
    pub robot_type: String,
    /// A data file is closed once it holds this many MB (default 100, LeRobot's).
    #[serde(default = "default_file_mb")]
    pub data_files_size_in_mb: usize,
    /// How the MCAP files are read (as `data.real_dataset` reads them).
    #[serde(default)]
    pub read: ReadOptions,
    /// The task of recordings without an `episode` metadata record (overrides the mapping's
    /// `[episode] task`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task: Option<String>,
    /// The instruction of recordings without an `/instruction` topic or metadata record
    /// (overrides the mapping's `[episode] instruction`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instruction: Option<String>,
}

fn default_horizon() -> usize {
    crate::geometry::DEFAULT_HORIZON
}
fn default_camera_name() -> String {
    crate::episode::recording::layout::DEFAULT_CAMERA.to_string()
}
fn default_robot_type() -> String {
    "franka_fr3".to_string()
}
fn default_file_mb() -> usize {
    100
}

pub struct LeRobotExport;

impl TypedOp for LeRobotExport {
    type Params = Params;
    const NAME: &'static str = "data.lerobot_export";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "teleop episodes + camera → a LeRobot v3.0 dataset with the waypoints y^r (`dataset`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(_params: &Params) -> Signature {
        Signature::new(&["episodes", "camera"], &["dataset"])
            .with_optional(&["mapping", "robot"])
            .trees(&["dataset"])
    }

    fn output_items(params: &Params) -> BTreeMap<String, usize> {
        params
            .n_real
            .map(|n| BTreeMap::from([("dataset".to_string(), n)]))
            .unwrap_or_default()
    }

    const CHECKS_INPUTS: bool = true;

    fn check_inputs(
        params: &Params,
        inputs: &BTreeMap<String, Producer<'_>>,
    ) -> Result<(), ParamsError> {
        check_episode_inputs(params.n_real, inputs)
    }

    fn check(params: &Params, _context: &PrepareContext) -> Result<serde_json::Value, ParamsError> {
        if params.horizon == 0 {
            return Err(ParamsError::at(
                "horizon",
                "the waypoint horizon K must be at least 1",
            ));
        }
        if params.data_files_size_in_mb == 0 {
            return Err(ParamsError::at(
                "data_files_size_in_mb",
                "must be at least 1",
            ));
        }
        let valid_name = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
        if params.camera_name.is_empty() || !params.camera_name.chars().all(valid_name) {
            return Err(ParamsError::at(
                "camera_name",
                format!("`{}` is not a feature name part", params.camera_name),
            )
            .with_hint("use letters, digits, `_` and `-`, e.g. `third_person`"));
        }
        Ok(serde_json::Value::Null)
    }

    fn run(params: &Params, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let camera = camera_from_bytes(&context.input_bytes("camera")?, "camera")?;
        let (mapping, robot) = recording_inputs(
            context,
            &params.read.camera,
            params.task.as_ref(),
            params.instruction.as_ref(),
        )?;
        // The recipe's camera is not imposed on the recording here (the dataset carries the
        // recorded one), as before; the frames are kept whole for the dataset's PNGs.
        let setup = ReadSetup {
            mapping: mapping.as_ref(),
            robot: robot.as_ref(),
            ..Default::default()
        };
        let episodes = read_input_episodes(context, &params.read, &setup, params.n_real)?;
        let out = context.work_dir().join("dataset");
        let options = ExportOptions {
            camera_name: params.camera_name.clone(),
            horizon: params.horizon,
            robot_type: Some(params.robot_type.clone()),
            data_files_size_in_mb: params.data_files_size_in_mb,
            chunks_size: 1000,
        };
        let summary = write_lerobot_dataset(&out, &episodes, &camera, &options).map_err(|e| {
            let e = e.within(&out, "dataset");
            OpError::new(format!("`{}`: {}", e.file.display(), e.detail)).with_hint(e.fix)
        })?;
        context.log(format!(
            "{} episodes, {} frames, {} tasks in {} data files",
            summary.episodes,
            summary.frames,
            summary.tasks,
            summary.data_files.len()
        ));
        context.put_output_dir("dataset", &out)?;
        Ok(())
    }
}
