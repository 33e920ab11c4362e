//! `data.rlds_export`: teleop episodes (an episode tree, as `data.real_dataset` reads them) and
//! the calibrated camera → a TFDS dataset of RLDS episodes (`rlds`, laid out
//! `<name>/<version>/…`), with the derived waypoints y^r as `observation/waypoints`
//! (`docs/formats.md`, "RLDS datasets"). `gra-repro export TARGET NODE.rlds --to DIR` writes it
//! where `tfds.builder_from_directory(DIR/rlds/<name>/<version>)` and OpenVLA-OFT's
//! `finetune.py --data_root_dir DIR/rlds --dataset_name <name>` open it.

use super::episode_inputs::{check_episode_inputs, read_input_episodes, recording_inputs};
use crate::artifact_formats::sources::camera_from_bytes;
use crate::engine::op::{OpError, ParamsError, PrepareContext, Producer, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::episode::dataset::rlds::{RldsOptions, write_rlds_dataset};
use crate::episode::{ReadOptions, ReadSetup};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The TFDS dataset name: OpenVLA-OFT's `--dataset_name` and the key of its entry in
    /// `OXE_DATASET_CONFIGS` (default `gra_real`; the paper-scale recipes use
    /// `gra_<task>_real`).
    #[serde(default = "default_name")]
    pub name: String,
    /// The dataset version, `MAJOR.MINOR.PATCH` (default `1.0.0`).
    #[serde(default = "default_version")]
    pub version: String,
    /// Export the first N episodes (by file name); `null` = all of them.
    #[serde(default)]
    pub n_real: Option<usize>,
    /// `[width, height]` the frames are downscaled to (area averaging), e.g. `[256, 256]` as
    /// LIBERO's RLDS data; `null` (default) = the recorded resolution.
    #[serde(default)]
    pub image_size: Option<[u32; 2]>,
    /// Waypoint horizon K of `observation/waypoints` (default 8, the paper's).
    #[serde(default = "default_horizon")]
    pub horizon: usize,
    /// A shard file is closed before it would pass this many MiB (default 256; each holds
    /// at least one episode).
    #[serde(default = "default_shard_mb")]
    pub shard_mb: usize,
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

fn default_name() -> String {
    "gra_real".to_string()
}
fn default_version() -> String {
    "1.0.0".to_string()
}
fn default_horizon() -> usize {
    crate::geometry::DEFAULT_HORIZON
}
fn default_shard_mb() -> usize {
    256
}

/// The domain writer's options of the parameters.
fn options(params: &Params) -> RldsOptions {
    RldsOptions {
        name: params.name.clone(),
        version: params.version.clone(),
        image_size: params.image_size.map(|[w, h]| (w, h)),
        horizon: params.horizon,
        shard_mb: params.shard_mb,
    }
}

pub struct RldsExport;

impl TypedOp for RldsExport {
    type Params = Params;
    const NAME: &'static str = "data.rlds_export";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "teleop episodes + camera → a TFDS dataset of RLDS episodes for OpenVLA-OFT (`rlds`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(_params: &Params) -> Signature {
        Signature::new(&["episodes", "camera"], &["rlds"])
            .with_optional(&["mapping", "robot"])
            .trees(&["rlds"])
    }

    fn output_items(params: &Params) -> BTreeMap<String, usize> {
        params
            .n_real
            .map(|n| BTreeMap::from([("rlds".to_string(), n)]))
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
        match options(params).problem() {
            Some(p) => Err(ParamsError::at(p.field, p.detail).with_hint(p.fix)),
            None => Ok(serde_json::Value::Null),
        }
    }

    fn run(params: &Params, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let camera = camera_from_bytes(&context.input_bytes("camera")?, "camera")?;
        let (mapping, robot) = recording_inputs(
            context,
            &params.read.camera,
            params.task.as_ref(),
            params.instruction.as_ref(),
        )?;
        // The frames are kept whole (resized, if asked, as the dataset is written).
        let setup = ReadSetup {
            mapping: mapping.as_ref(),
            robot: robot.as_ref(),
            ..Default::default()
        };
        let episodes = read_input_episodes(context, &params.read, &setup, params.n_real)?;
        let out = context.work_dir().join("rlds");
        let summary =
            write_rlds_dataset(&out, &episodes, &camera, &options(params)).map_err(|e| {
                let e = e.within(&out, "rlds");
                OpError::new(format!("`{}`: {}", e.file.display(), e.detail)).with_hint(e.fix)
            })?;
        context.log(format!(
            "{} episodes, {} steps in {} shards ({} bytes of examples)",
            summary.episodes,
            summary.steps,
            summary.shards.len(),
            summary.num_bytes
        ));
        context.put_output_dir("rlds", &out)?;
        Ok(())
    }
}
