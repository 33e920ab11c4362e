//! `data.lerobot_dataset`: a LeRobot v3.0 dataset tree written by `data.lerobot_export` (from
//! that op, or from a `source` node naming a dataset folder) → the same `dataset` and `stats`
//! as `data.real_dataset` makes from the episodes it was exported from (same parameters, same
//! bytes). The waypoints are projected through the `camera` input when it is connected, else
//! through the camera the dataset records (`meta/gra_repro.toml`).

use crate::artifact_formats::sources::camera_from_bytes;
use crate::engine::op::{OpError, ParamsError, PrepareContext, Producer, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::episode::lerobot::read_lerobot_dataset;
use crate::episode::{ChunkParams, NormalizationParams, RealDatasetParams, build_real_dataset};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `data.real_dataset`'s parameters, without its MCAP `read` options.
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Use the first N episodes (by `episode_index`); `null` = all of them.
    #[serde(default)]
    pub n_real: Option<usize>,
    /// Model input size in pixels (default 96×96).
    #[serde(default = "default_side")]
    pub image_width: u32,
    #[serde(default = "default_side")]
    pub image_height: u32,
    /// Waypoint horizon K (default 8, the paper's).
    #[serde(default = "default_horizon")]
    pub horizon: usize,
    /// Chunk length L (default 24) and tail rule (default `pad_neutral`).
    #[serde(default)]
    pub chunk: ChunkParams,
    /// No sample starts at an idle step (default true; OpenVLA's no-op filter).
    #[serde(default = "default_true")]
    pub skip_idle: bool,
    /// Gripper handling (default `normalized`).
    #[serde(default)]
    pub normalization: NormalizationParams,
}

fn default_side() -> u32 {
    96
}
fn default_horizon() -> usize {
    crate::geometry::DEFAULT_HORIZON
}
fn default_true() -> bool {
    true
}

pub struct LeRobotDataset;

impl TypedOp for LeRobotDataset {
    type Params = Params;
    const NAME: &'static str = "data.lerobot_dataset";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "a LeRobot v3.0 dataset (+ camera) → training dataset and action statistics, as data.real_dataset";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(_params: &Params) -> Signature {
        Signature::new(&["dataset"], &["dataset", "stats"])
            .with_optional(&["camera"])
            .files(&[("dataset", "gradset"), ("stats", "json")])
    }

    const CHECKS_INPUTS: bool = true;

    fn check_inputs(
        params: &Params,
        inputs: &BTreeMap<String, Producer<'_>>,
    ) -> Result<(), ParamsError> {
        crate::ops::plan_checks::at_most_recorded(params.n_real, "n_real", "dataset", inputs)
    }

    fn check(params: &Params, _context: &PrepareContext) -> Result<serde_json::Value, ParamsError> {
        if params.n_real == Some(0) {
            return Err(ParamsError::at("n_real", "must be at least 1")
                .with_hint("use null for every episode"));
        }
        if params.chunk.length == 0 {
            return Err(ParamsError::at(
                "chunk",
                "the chunk length L must be at least 1",
            ));
        }
        Ok(serde_json::Value::Null)
    }

    fn run(params: &Params, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let dir = context.work_dir().join("dataset");
        context.materialize_input("dataset", &dir)?;
        let read = read_lerobot_dataset(&dir, params.n_real).map_err(|e| {
            let e = e.within(&dir, "dataset");
            OpError::new(format!("`{}`: {}", e.file.display(), e.detail)).with_hint(e.fix)
        })?;
        let camera = if context.has_input("camera") {
            camera_from_bytes(&context.input_bytes("camera")?, "camera")?
        } else {
            read.waypoint_camera.clone()
        };
        let dataset_params = RealDatasetParams {
            image_width: params.image_width,
            image_height: params.image_height,
            horizon: params.horizon,
            chunk: params.chunk,
            normalization: params.normalization,
            skip_idle: params.skip_idle,
        };
        let dataset = build_real_dataset(&read.episodes, &camera, &dataset_params, None)?;
        context.log(format!(
            "{} rows from {} episodes",
            dataset.len(),
            read.episodes.len()
        ));
        let stats = dataset
            .info
            .action_stats
            .clone()
            .ok_or_else(|| OpError::new("the real dataset came without action statistics"))?;
        context.put_output_bytes("dataset", &dataset.to_bytes())?;
        context.put_output_bytes("stats", stats.to_json().as_bytes())?;
        Ok(())
    }
}
