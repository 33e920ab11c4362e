//! `data.real_dataset`: episodes (an episode tree: gra-repro's teleop episodes, or a user's
//! recordings — MCAP files and rosbag2 folders — from a `source` node) and the calibrated
//! camera → the binary training dataset (frames, instruction ids, normalized chunks of L
//! actions, future waypoints y^r, current EE pixel; `docs/formats.md` §3) and the
//! normalization statistics (§2) used to un-normalize. `n_real` takes the first N episodes,
//! so N_real = 25 and 100 come from the same teleop node. Optional inputs: `mapping` (a
//! reader mapping file, `mappings/*.toml`: which topic plays which role) and `robot` (the
//! URDF for joint names and FK, default each episode's attachment). Every recording is
//! validated as `gra-repro episode check` validates it, and all problems of all recordings
//! are one error naming the user's files.

use super::episode_inputs::{check_episode_inputs, read_input_episodes, recording_inputs};
use crate::artifact_formats::sources::camera_from_bytes;
use crate::engine::op::{OpError, ParamsError, PrepareContext, Producer, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::episode::frame_resize::resize_area;
use crate::episode::{FrameUse, ReadOptions, ReadSetup, RealDatasetParams, build_real_dataset};
use crate::image::RgbImage;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Use the first N episodes (by file name); `null` = all of them.
    #[serde(default)]
    pub n_real: Option<usize>,
    /// Rows: model input size, horizon K, chunking, idle-step filter, gripper handling (keys
    /// `image_width`, `image_height`, `horizon`, `chunk`, `skip_idle`, `normalization`; shared
    /// with `data.lerobot_dataset`).
    #[serde(flatten)]
    pub rows: RealDatasetParams,
    /// How the MCAP files are read (camera topic, control rate, resampling, gaps).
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

pub struct RealDataset;

impl TypedOp for RealDataset {
    type Params = Params;
    const NAME: &'static str = "data.real_dataset";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "episodes + camera (+ mapping, robot) → training dataset and action statistics (`dataset`, `stats`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(_params: &Params) -> Signature {
        Signature::new(&["episodes", "camera"], &["dataset", "stats"])
            .with_optional(&["mapping", "robot"])
            .files(&[("dataset", "gradset"), ("stats", "json")])
    }

    const CHECKS_INPUTS: bool = true;

    fn check_inputs(
        params: &Params,
        inputs: &BTreeMap<String, Producer<'_>>,
    ) -> Result<(), ParamsError> {
        check_episode_inputs(params.n_real, inputs)
    }

    fn check(params: &Params, _context: &PrepareContext) -> Result<serde_json::Value, ParamsError> {
        if params.rows.chunk.length == 0 {
            return Err(ParamsError::at(
                "chunk",
                "the chunk length L must be at least 1",
            ));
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
        // Each frame is resized to the model's resolution as it is read, so the episodes
        // hold the rows' frames, not the recording's: the same bytes as resizing later
        // (`resize_area` of a frame already at the target size is the identity).
        let (width, height) = (params.rows.image_width, params.rows.image_height);
        let resize = move |frame: RgbImage| resize_area(&frame, width, height);
        let setup = ReadSetup {
            mapping: mapping.as_ref(),
            robot: robot.as_ref(),
            camera: Some(&camera),
            frames: FrameUse::Map(&resize),
        };
        let episodes = read_input_episodes(context, &params.read, &setup, params.n_real)?;
        let dataset = build_real_dataset(&episodes, &camera, &params.rows, None)?;
        context.log(format!(
            "{} rows from {} episodes",
            dataset.len(),
            episodes.len()
        ));
        // The rows hold their own frames: the episodes' go before the dataset is written.
        drop(episodes);
        let stats = dataset
            .info
            .action_stats
            .clone()
            .ok_or_else(|| OpError::new("the real dataset came without action statistics"))?;
        context.put_output_written("dataset", |mut sink| dataset.write_to(&mut sink))?;
        context.put_output_bytes("stats", stats.to_json().as_bytes())?;
        Ok(())
    }
}
