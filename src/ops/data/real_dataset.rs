//! `data.real_dataset`: teleop episodes (an episode tree) and the calibrated camera → the
//! binary training dataset (frames, instruction ids, normalized chunks of L actions, future
//! waypoints y^r, current EE pixel; `docs/formats.md` §3) and the normalization statistics
//! (§2) used to un-normalize. `n_real` takes the first N episodes, so N_real = 25 and 100 come
//! from the same teleop node.

use crate::artifact_formats::episode_tree::read_episode_tree;
use crate::artifact_formats::sources::camera_from_bytes;
use crate::engine::op::{OpError, ParamsError, PrepareContext, Producer, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::episode::{
    ChunkParams, NormalizationParams, ReadOptions, RealDatasetParams, build_real_dataset,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Use the first N episodes (by file name); `null` = all of them.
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
    /// Chunk length L (default 24) and tail rule (default `pad_neutral`; OFT's `drop` would cut
    /// the release out of episodes that stop when the task is done, as the simulated teleop's do).
    #[serde(default)]
    pub chunk: ChunkParams,
    /// No sample starts at an idle step: no motion, the same gripper command, the fingers still
    /// (default true; OpenVLA's no-op filter).
    #[serde(default = "default_true")]
    pub skip_idle: bool,
    /// Gripper handling (default `normalized`: all 7 dims in [-1, 1], the paper's).
    #[serde(default)]
    pub normalization: NormalizationParams,
    /// How the MCAP files are read (camera topic, control rate, resampling, gaps).
    #[serde(default)]
    pub read: ReadOptions,
}

fn default_side() -> u32 {
    96
}
fn default_horizon() -> usize {
    8
}
fn default_true() -> bool {
    true
}

pub struct RealDataset;

impl TypedOp for RealDataset {
    type Params = Params;
    const NAME: &'static str = "data.real_dataset";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "teleop episodes + camera → training dataset and action statistics (`dataset`, `stats`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(_params: &Params) -> Signature {
        Signature::new(&["episodes", "camera"], &["dataset", "stats"])
            .files(&[("dataset", "gradset"), ("stats", "json")])
    }

    const CHECKS_INPUTS: bool = true;

    fn check_inputs(
        params: &Params,
        inputs: &BTreeMap<String, Producer<'_>>,
    ) -> Result<(), ParamsError> {
        crate::ops::plan_checks::at_most_recorded(params.n_real, "n_real", "episodes", inputs)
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
        let camera = camera_from_bytes(&context.input_bytes("camera")?, "camera")?;
        let dir = context.work_dir().join("episodes");
        context.materialize_input("episodes", &dir)?;
        let episodes = read_episode_tree(&dir, &params.read, params.n_real).map_err(|e| {
            OpError::new(e.within(&dir, "episodes").to_string())
                .with_hint("record more episodes in the teleop node, or lower `n_real`")
        })?;
        let dataset_params = RealDatasetParams {
            image_width: params.image_width,
            image_height: params.image_height,
            horizon: params.horizon,
            chunk: params.chunk,
            normalization: params.normalization,
            skip_idle: params.skip_idle,
        };
        let dataset = build_real_dataset(&episodes, &camera, &dataset_params, None)?;
        context.log(format!(
            "{} rows from {} episodes",
            dataset.len(),
            episodes.len()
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
