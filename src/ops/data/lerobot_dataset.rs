//! `data.lerobot_dataset`: a LeRobot v3.0 dataset tree → training `dataset` and `stats`, as
//! `data.real_dataset` makes them. A dataset written by `data.lerobot_export` (from that op, or
//! a `source` node naming its folder) gives the same bytes as `data.real_dataset` on the
//! episodes it was exported from; its waypoints are projected through input `camera` when
//! connected, else through the camera it records (`meta/gra_repro.toml`). Any other dataset
//! (image or video features) is read through the `features` mapping, with input `camera` and,
//! for the joint count and FK, input `robot`.

use crate::artifact_formats::sources::{camera_from_bytes, robot_from_bytes};
use crate::engine::op::{OpError, ParamsError, PrepareContext, Producer, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use crate::episode::dataset::lerobot::{
    EXTRA_PATH, FeatureMapping, LeRobotError, MappedSetup, read_info, read_lerobot_dataset,
    read_mapped_lerobot_dataset,
};
use crate::episode::{RealDatasetParams, build_real_dataset};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `data.real_dataset`'s parameters without its MCAP `read` options, plus the feature mapping
/// of a dataset gra-repro did not write.
#[derive(Clone, Debug, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Use the first N episodes (by `episode_index`); `null` = all of them.
    #[serde(default)]
    pub n_real: Option<usize>,
    /// Rows: as `data.real_dataset`'s (`image_width`, `image_height`, `horizon`, `chunk`,
    /// `skip_idle`, `normalization`).
    #[serde(flatten)]
    pub rows: RealDatasetParams,
    /// Which features are the frames, the joints and the gripper (and the EE pose and actions,
    /// if any), for a dataset without `meta/gra_repro.toml`; it then needs input `camera`, and
    /// input `robot` for the joint count and FK.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub features: Option<FeatureMapping>,
    /// The task identifier of a mapped dataset's episodes (default empty; LeRobot's task is
    /// the instruction text, which becomes the instruction).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task: Option<String>,
}

pub struct LeRobotDataset;

impl TypedOp for LeRobotDataset {
    type Params = Params;
    const NAME: &'static str = "data.lerobot_dataset";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "a LeRobot v3.0 dataset (+ camera, robot) → training dataset and action statistics, as data.real_dataset";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(_params: &Params) -> Signature {
        Signature::new(&["dataset"], &["dataset", "stats"])
            .with_optional(&["camera", "robot"])
            .files(&[("dataset", "gradset"), ("stats", "json")])
    }

    const CHECKS_INPUTS: bool = true;

    fn check_inputs(
        params: &Params,
        inputs: &BTreeMap<String, Producer<'_>>,
    ) -> Result<(), ParamsError> {
        crate::ops::plan_checks::at_most_recorded(params.n_real, "n_real", "dataset", inputs)?;
        if params.features.is_some() && !inputs.contains_key("camera") {
            return Err(ParamsError::at(
                "features",
                "a mapped dataset needs the calibrated camera its frames were taken with",
            )
            .with_hint("connect input `camera` (a calibration file, `cameras/*.toml`)"));
        }
        if let Some(robot) = crate::ops::plan_checks::source_robot("robot", inputs) {
            robot?;
        }
        // A source folder of a dataset gra-repro did not write needs the mapping; its
        // info.json is read here, so a wrong version fails the plan too.
        let source_dir = (inputs.get("dataset"))
            .filter(|p| p.op == "source" && p.local["kind"] == "dir")
            .and_then(|p| Some((p.local["path"].as_str()?, p.source_path()?)));
        if let Some((dir, shown)) = source_dir.map(|(d, s)| (std::path::Path::new(d), s)) {
            let at_input = |message: String, hint: String| ParamsError {
                path: Vec::new(),
                message: format!("input `dataset`: {message}"),
                hint: Some(hint),
            };
            read_info(dir).map_err(|e| {
                let e = e.within(dir, &shown.display().to_string());
                at_input(format!("`{}`: {}", e.file.display(), e.detail), e.fix)
            })?;
            if params.features.is_none() && !dir.join(EXTRA_PATH).exists() {
                return Err(at_input(
                    format!(
                        "`{}` was not written by gra-repro (no `{EXTRA_PATH}`)",
                        shown.display()
                    ),
                    "map its features with `features = { image = \"observation.images.…\" }` \
                     and connect `camera` (and `robot` for FK); docs/formats.md, \"LeRobot \
                     datasets\""
                        .into(),
                ));
            }
        }
        Ok(())
    }

    fn check(params: &Params, _context: &PrepareContext) -> Result<serde_json::Value, ParamsError> {
        if params.n_real == Some(0) {
            return Err(ParamsError::at("n_real", "must be at least 1")
                .with_hint("use null for every episode"));
        }
        if params.task.is_some() && params.features.is_none() {
            return Err(ParamsError::at(
                "task",
                "only a mapped dataset takes its task from the node",
            )
            .with_hint("gra-repro's datasets keep each episode's task in `meta/gra_repro.toml`"));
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
        let dir = context.work_dir().join("dataset");
        context.materialize_input("dataset", &dir)?;
        let user = (context.input_source_path("dataset"))
            .map_or("dataset".to_string(), |p| p.display().to_string());
        let read_error = |e: LeRobotError| {
            let e = e.within(&dir, &user);
            OpError::new(format!("`{}`: {}", e.file.display(), e.detail)).with_hint(e.fix)
        };
        let camera = match context.has_input("camera") {
            true => Some(camera_from_bytes(
                &context.input_bytes("camera")?,
                "camera",
            )?),
            false => None,
        };
        let (episodes, camera) = match (&params.features, camera) {
            (Some(mapping), Some(camera)) => {
                let robot = match context.has_input("robot") {
                    true => Some(robot_from_bytes(&context.input_bytes("robot")?, "robot")?),
                    false => None,
                };
                let setup = MappedSetup {
                    mapping,
                    camera: &camera,
                    robot: robot.as_ref().map(|(urdf, robot)| (robot, urdf.as_str())),
                    task: params.task.as_deref().unwrap_or(""),
                };
                let episodes =
                    read_mapped_lerobot_dataset(&dir, params.n_real, &setup).map_err(read_error)?;
                (episodes, camera)
            }
            (Some(_), None) => return Err(OpError::new("a mapped dataset needs input `camera`")),
            (None, camera) => {
                let read = read_lerobot_dataset(&dir, params.n_real).map_err(read_error)?;
                (read.episodes, camera.unwrap_or(read.waypoint_camera))
            }
        };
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
