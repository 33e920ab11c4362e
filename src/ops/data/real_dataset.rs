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

use crate::artifact_formats::FormatError;
use crate::artifact_formats::episode_tree::read_recordings;
use crate::artifact_formats::sources::{camera_from_bytes, robot_from_bytes};
use crate::engine::op::{OpError, ParamsError, PrepareContext, Producer, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::episode::frame_resize::resize_area;
use crate::episode::{
    EpisodeMapping, FrameUse, ReadOptions, ReadSetup, RealDatasetParams, build_real_dataset,
};
use crate::image::RgbImage;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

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

/// The mapping of input `mapping` when a `source` node feeds it from a file, parsed at plan
/// time so a bad mapping fails `plan` at the node.
fn check_source_mapping(inputs: &BTreeMap<String, Producer<'_>>) -> Result<(), ParamsError> {
    let Some(producer) = inputs.get("mapping") else {
        return Ok(());
    };
    if producer.op != "source" || producer.local["kind"] != "file" {
        return Ok(());
    }
    let Some(path) = producer.local["path"].as_str() else {
        return Ok(());
    };
    let shown = producer.source_path().unwrap_or_else(|| path.into());
    let text = std::fs::read_to_string(path).map_err(|e| ParamsError {
        path: Vec::new(),
        message: format!("input `mapping` (`{}`): {e}", shown.display()),
        hint: None,
    })?;
    EpisodeMapping::from_toml(&text, &shown)
        .map(|_| ())
        .map_err(|e| {
            let (message, hint) = match e.split_once("\n\nhint: ") {
                Some((m, h)) => (m.to_string(), Some(h.to_string())),
                None => (e, None),
            };
            ParamsError {
                path: Vec::new(),
                message: format!("input `mapping`: {message}"),
                hint,
            }
        })
}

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
        crate::ops::plan_checks::at_most_recorded(params.n_real, "n_real", "episodes", inputs)?;
        if let Some(robot) = crate::ops::plan_checks::source_robot("robot", inputs) {
            robot?;
        }
        check_source_mapping(inputs)
    }

    fn check(params: &Params, _context: &PrepareContext) -> Result<serde_json::Value, ParamsError> {
        if params.n_real == Some(0) {
            return Err(ParamsError::at("n_real", "must be at least 1")
                .with_hint("use null for every episode"));
        }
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
        let mut mapping = match context.has_input("mapping") {
            true => {
                let name = context
                    .input_source_path("mapping")
                    .map_or("mapping".to_string(), |p| p.display().to_string());
                let text = String::from_utf8(context.input_bytes("mapping")?)
                    .map_err(|_| OpError::new(format!("`{name}`: is not UTF-8 text")))?;
                Some(EpisodeMapping::from_toml(&text, Path::new(&name)).map_err(OpError::new)?)
            }
            false => None,
        };
        if mapping.is_none() && (params.task.is_some() || params.instruction.is_some()) {
            mapping = Some(EpisodeMapping::gra_layout(&params.read.camera));
        }
        if let Some(mapping) = &mut mapping {
            if params.task.is_some() {
                mapping.episode.task = params.task.clone();
            }
            if params.instruction.is_some() {
                mapping.episode.instruction = params.instruction.clone();
            }
        }
        let robot = match context.has_input("robot") {
            true => Some(robot_from_bytes(&context.input_bytes("robot")?, "robot")?.1),
            false => None,
        };
        let dir = context.work_dir().join("episodes");
        context.materialize_input("episodes", &dir)?;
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
        let user_path = context.input_source_path("episodes");
        let episodes = read_recordings(&dir, &params.read, &setup, params.n_real)
            .map_err(|e| read_error(e, &dir, user_path.as_deref(), params))?;
        let dataset = build_real_dataset(&episodes, &camera, &params.rows, None)?;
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

/// A read error naming the user's files (a `source` node's folder) or the input, with the
/// hint that fits where the episodes come from.
fn read_error(
    error: FormatError,
    dir: &Path,
    user_path: Option<&Path>,
    params: &Params,
) -> OpError {
    let too_few = error.detail.contains("were asked for");
    // A folder error that carries its own fix (subfolders holding the recordings) keeps it.
    let (mut error, own_hint) = match error.detail.split_once("\n\nhint: ") {
        Some((detail, hint)) => {
            let hint = hint.to_string();
            (FormatError::new(&error.path, detail), Some(hint))
        }
        None => (error, None),
    };
    match user_path {
        Some(user) => {
            error = error.within(dir, &user.display().to_string());
            let hint = if let Some(hint) = own_hint {
                hint
            } else if too_few {
                "lower `n_real`, or add recordings to the folder".to_string()
            } else {
                format!(
                    "check the recordings with `gra-repro episode check {} --mapping \
                     <MAPPING> --robot <URDF> --camera <CAMERA>{}`, which reports the same \
                     problems, one line per recording",
                    user.display(),
                    if params.read.control_hz != 10.0 {
                        format!(" --control-hz {}", params.read.control_hz)
                    } else {
                        String::new()
                    }
                )
            };
            OpError::new(error.to_string()).with_hint(hint)
        }
        None => {
            let error = OpError::new(error.within(dir, "episodes").to_string());
            if let Some(hint) = own_hint {
                error.with_hint(hint)
            } else if too_few {
                error.with_hint("record more episodes in the teleop node, or lower `n_real`")
            } else {
                error
            }
        }
    }
}
