//! Writes episodes as a LeRobot v3.0 dataset (layout in the module doc of `super`). Steps:
//! check the episodes fit one feature set, compute each frame's derived waypoints y^r (the one
//! waypoint function, `geometry::waypoints_from_normalized`, over the EE path projected through
//! the recipe's camera), encode the frames as PNG, then write the data files (one row group per
//! episode; a new file once one holds `data_files_size_in_mb`, as LeRobot rolls its files),
//! the per-episode rows, the tasks, the statistics, `info.json` and `meta/gra_repro.toml`.
//! Same episodes and options, same bytes.

use super::error::LeRobotError;
use super::extra::{EXTRA_FORMAT, EpisodeRecord, GraReproExtra};
use super::info::{Feature, Features, LeRobotInfo};
use super::parquet_files::{
    arrow_type, bool_column, f32_column, f32_list, f64_list, i64_column, image_column, io_error,
    string_column, write_parquet,
};
use super::stats::{FeatureStats, image_stats, vector_stats};
use super::*;
use crate::camera::Camera;
use crate::episode::Episode;
use crate::episode::recording::calibration_file::CameraCalibration;
use crate::geometry::{project_path, waypoints_from_normalized};
use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::{ArrayRef, RecordBatch};
use arrow_schema::{Field, Schema};
use nalgebra::Point3;
use parquet::file::metadata::KeyValue;
use rayon::prelude::*;
use serde_json::{Value, json};
use std::path::Path;
use std::sync::Arc;

/// How the dataset is written.
#[derive(Clone, Debug, PartialEq)]
pub struct ExportOptions {
    /// The camera name in `observation.images.<camera>`.
    pub camera_name: String,
    /// K of `observation.waypoints`.
    pub horizon: usize,
    /// `robot_type` of `info.json`.
    pub robot_type: Option<String>,
    /// A data file is closed once it holds this many MB (LeRobot's default 100).
    pub data_files_size_in_mb: usize,
    /// Files per chunk folder (LeRobot's default 1000).
    pub chunks_size: usize,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            camera_name: crate::episode::recording::layout::DEFAULT_CAMERA.to_string(),
            horizon: crate::geometry::DEFAULT_HORIZON,
            robot_type: None,
            data_files_size_in_mb: 100,
            chunks_size: 1000,
        }
    }
}

/// What was written.
#[derive(Clone, Debug, PartialEq)]
pub struct ExportSummary {
    pub episodes: usize,
    pub frames: usize,
    pub tasks: usize,
    /// Paths of the data files, relative to the dataset folder.
    pub data_files: Vec<String>,
}

/// One episode's columns, ready to write.
struct EpisodeColumns {
    pngs: Vec<Vec<u8>>,
    state: Vec<f64>,
    ee_pose: Vec<f64>,
    action: Vec<f64>,
    waypoints: Vec<f32>,
    waypoints_valid: Vec<bool>,
    timestamp: Vec<f32>,
    task_index: usize,
}

impl EpisodeColumns {
    fn frames(&self) -> usize {
        self.pngs.len()
    }
    /// Roughly what the episode adds to a data file, for rolling files.
    fn estimated_bytes(&self) -> usize {
        let numbers = self.state.len() + self.ee_pose.len() + self.action.len();
        self.pngs.iter().map(Vec::len).sum::<usize>()
            + 8 * numbers
            + 4 * self.waypoints.len()
            + 40 * self.frames()
    }
}

/// The shape every episode must share, taken from the first.
struct Shape {
    fps: u32,
    control_hz: f64,
    width: u32,
    height: u32,
    joints: usize,
}

fn check_shape(dir: &Path, episodes: &[Episode]) -> Result<Shape, LeRobotError> {
    let refuse = |detail: String, fix: &str| LeRobotError::new(dir, detail, fix);
    let first = episodes
        .first()
        .ok_or_else(|| refuse("no episode to write".into(), "give at least one episode"))?;
    let Some(step) = first.steps.first() else {
        return Err(refuse(
            format!("episode `{}` has no step", first.meta.episode_id),
            "leave empty episodes out",
        ));
    };
    let hz = first.control_hz;
    if !(hz >= 1.0 && hz.fract() == 0.0 && hz <= u32::MAX as f64) {
        return Err(refuse(
            format!("control rate {hz} Hz is not a whole number of frames per second"),
            "LeRobot's `fps` is an integer: read the episodes at a whole control rate \
             (`read.control_hz`)",
        ));
    }
    let shape = Shape {
        fps: hz as u32,
        control_hz: hz,
        width: step.image.width,
        height: step.image.height,
        joints: step.joint_positions_rad.len(),
    };
    for episode in episodes {
        let id = &episode.meta.episode_id;
        if episode.control_hz != hz {
            return Err(refuse(
                format!(
                    "episode `{id}` runs at {} Hz, the first at {hz} Hz",
                    episode.control_hz
                ),
                "a LeRobot dataset has one `fps`: read every episode at the same control rate",
            ));
        }
        if episode.steps.is_empty() {
            return Err(refuse(
                format!("episode `{id}` has no step"),
                "leave empty episodes out",
            ));
        }
        for (t, step) in episode.steps.iter().enumerate() {
            if (step.image.width, step.image.height) != (shape.width, shape.height) {
                return Err(refuse(
                    format!(
                        "episode `{id}` step {t}: frame {}×{}, the first episode's {}×{}",
                        step.image.width, step.image.height, shape.width, shape.height
                    ),
                    "a LeRobot image feature has one shape: record every episode at one resolution",
                ));
            }
            if step.joint_positions_rad.len() != shape.joints {
                return Err(refuse(
                    format!(
                        "episode `{id}` step {t}: {} joint positions, the first step {}",
                        step.joint_positions_rad.len(),
                        shape.joints
                    ),
                    "every step must carry the same arm joints",
                ));
            }
        }
    }
    Ok(shape)
}

fn names(prefix_names: &[String]) -> Value {
    json!(prefix_names)
}

/// The features of a dataset written from episodes of `shape` with horizon `horizon`.
fn features(shape: &Shape, options: &ExportOptions) -> Features {
    let mut state_names: Vec<String> = (1..=shape.joints)
        .map(|j| format!("joint_{j}_rad"))
        .collect();
    state_names.push("gripper_width_m".into());
    let pose_names: Vec<String> = ["x_m", "y_m", "z_m", "qx", "qy", "qz", "qw"]
        .map(String::from)
        .to_vec();
    let action_names: Vec<String> = crate::episode::recording::layout::ACTION_LABEL
        .split(',')
        .map(String::from)
        .collect();
    let waypoint_names: Vec<String> = (1..=options.horizon)
        .flat_map(|k| [format!("u_{k}"), format!("v_{k}")])
        .collect();
    let f = |name: &str, feature: Feature| (name.to_string(), feature);
    Features(vec![
        f(
            &image_feature(&options.camera_name),
            Feature::new(
                "image",
                &[shape.height as usize, shape.width as usize, 3],
                json!(["height", "width", "channels"]),
            ),
        ),
        f(
            STATE,
            Feature::new("float64", &[shape.joints + 1], names(&state_names)),
        ),
        f(EE_POSE, Feature::new("float64", &[7], names(&pose_names))),
        f(
            WAYPOINTS,
            Feature::new("float32", &[2 * options.horizon], names(&waypoint_names)),
        ),
        f(WAYPOINTS_VALID, Feature::new("bool", &[1], Value::Null)),
        f(ACTION, Feature::new("float64", &[7], names(&action_names))),
        f(TIMESTAMP, Feature::new("float32", &[1], Value::Null)),
        f(FRAME_INDEX, Feature::new("int64", &[1], Value::Null)),
        f(EPISODE_INDEX, Feature::new("int64", &[1], Value::Null)),
        f(INDEX, Feature::new("int64", &[1], Value::Null)),
        f(TASK_INDEX, Feature::new("int64", &[1], Value::Null)),
    ])
}

/// One episode's columns: PNG frames (encoded in parallel), state, pose, actions, y^r.
fn episode_columns(
    episode: &Episode,
    camera: &Camera,
    horizon: usize,
    task_index: usize,
) -> Result<EpisodeColumns, String> {
    let positions: Vec<Point3<f64>> = (episode.steps.iter())
        .map(|s| s.ee_pose.translation.vector.into())
        .collect();
    let path = project_path(&positions, camera);
    let waypoints = waypoints_from_normalized(&path, horizon).map_err(|e| e.to_string())?;
    let pngs = (episode.steps.par_iter())
        .map(|s| s.image.to_png().map_err(|e| e.to_string()))
        .collect::<Result<Vec<_>, _>>()?;
    let mut columns = EpisodeColumns {
        pngs,
        state: Vec::new(),
        ee_pose: Vec::new(),
        action: Vec::new(),
        waypoints: Vec::new(),
        waypoints_valid: waypoints.valid,
        timestamp: Vec::new(),
        task_index,
    };
    for (step, target) in episode.steps.iter().zip(&waypoints.targets) {
        columns.state.extend(&step.joint_positions_rad);
        columns.state.push(step.gripper_width_m);
        let t = step.ee_pose.translation.vector;
        let q = step.ee_pose.rotation.into_inner();
        columns.ee_pose.extend([t.x, t.y, t.z, q.i, q.j, q.k, q.w]);
        columns.action.extend(step.action);
        columns.waypoints.extend(target.iter().map(|&v| v as f32));
        columns.timestamp.push((step.time_ns as f64 / 1e9) as f32);
    }
    Ok(columns)
}

/// The Hugging Face `datasets` feature description of `features` (the `huggingface` key of
/// a data file's metadata, which `datasets` reads to decode images when no features are
/// given; `feature_utils.py`'s mapping: `image` → `Image`, shape `[1]` → `Value`, `[n]` →
/// a fixed-length `List`).
fn huggingface_metadata(features: &Features) -> String {
    let mut described = serde_json::Map::new();
    for (name, feature) in &features.0 {
        let value = if feature.dtype == "image" {
            json!({"_type": "Image"})
        } else if feature.shape == [1] {
            json!({"dtype": feature.dtype, "_type": "Value"})
        } else {
            json!({
                "feature": {"dtype": feature.dtype, "_type": "Value"},
                "length": feature.len(),
                "_type": "List",
            })
        };
        described.insert(name.clone(), value);
    }
    json!({"info": {"features": described}}).to_string()
}

/// Writes `episodes` as a LeRobot dataset into `dir` (created; it should be empty), with the
/// waypoints projected through `waypoint_camera`.
pub fn write_lerobot_dataset(
    dir: &Path,
    episodes: &[Episode],
    waypoint_camera: &Camera,
    options: &ExportOptions,
) -> Result<ExportSummary, LeRobotError> {
    let shape = check_shape(dir, episodes)?;
    if options.horizon == 0 || options.chunks_size == 0 || options.data_files_size_in_mb == 0 {
        return Err(LeRobotError::new(
            dir,
            "horizon, chunks_size and data_files_size_in_mb must be at least 1",
            "raise the parameter that is 0",
        ));
    }
    let features = features(&shape, options);
    // Tasks are the instruction texts, indexed in order of first appearance.
    let mut tasks: Vec<&str> = Vec::new();
    let mut columns = Vec::with_capacity(episodes.len());
    for episode in episodes {
        let instruction = episode.meta.instruction.as_str();
        let task_index = match tasks.iter().position(|t| *t == instruction) {
            Some(i) => i,
            None => {
                tasks.push(instruction);
                tasks.len() - 1
            }
        };
        let c = episode_columns(episode, waypoint_camera, options.horizon, task_index).map_err(
            |e| {
                LeRobotError::new(
                    dir,
                    format!("episode `{}`: {e}", episode.meta.episode_id),
                    "check the episode's frames and the camera",
                )
            },
        )?;
        columns.push(c);
    }
    let placement = place_in_files(&columns, options);
    let data_files = write_data_files(dir, &features, &columns, &placement)?;
    write_episode_rows(dir, episodes, &columns, &placement, &tasks)?;
    write_tasks(dir, &tasks)?;
    write_stats(dir, &features, episodes, &columns)?;
    let frames: usize = columns.iter().map(EpisodeColumns::frames).sum();
    let info = LeRobotInfo {
        codebase_version: CODEBASE_VERSION.to_string(),
        robot_type: options.robot_type.clone(),
        fps: shape.fps,
        total_episodes: episodes.len(),
        total_frames: frames,
        total_tasks: tasks.len(),
        chunks_size: options.chunks_size,
        data_files_size_in_mb: options.data_files_size_in_mb,
        video_files_size_in_mb: 200,
        data_path: DATA_PATH_TEMPLATE.to_string(),
        video_path: None,
        features,
        splits: [("train".to_string(), format!("0:{}", episodes.len()))].into(),
    };
    write_text(dir, INFO_PATH, &pretty_json(&info))?;
    write_extra(dir, episodes, waypoint_camera, &shape, options)?;
    Ok(ExportSummary {
        episodes: episodes.len(),
        frames,
        tasks: tasks.len(),
        data_files,
    })
}

/// `(chunk_index, file_index)` of each episode's data file.
fn place_in_files(columns: &[EpisodeColumns], options: &ExportOptions) -> Vec<(usize, usize)> {
    let limit = options.data_files_size_in_mb * 1024 * 1024;
    let (mut chunk, mut file, mut bytes) = (0, 0, 0usize);
    let mut placement = Vec::with_capacity(columns.len());
    for c in columns {
        let size = c.estimated_bytes();
        if bytes > 0 && bytes + size > limit {
            // LeRobot's `update_chunk_file_indices`.
            if file + 1 == options.chunks_size {
                (chunk, file) = (chunk + 1, 0);
            } else {
                file += 1;
            }
            bytes = 0;
        }
        bytes += size;
        placement.push((chunk, file));
    }
    placement
}

fn write_data_files(
    dir: &Path,
    features: &Features,
    columns: &[EpisodeColumns],
    placement: &[(usize, usize)],
) -> Result<Vec<String>, LeRobotError> {
    let fields: Vec<Field> = (features.0.iter())
        .map(|(name, f)| Field::new(name, arrow_type(&f.dtype, f.len()), true))
        .collect();
    let schema = Arc::new(Schema::new(fields));
    let metadata = huggingface_metadata(features);
    let state_width = features.get(STATE).map_or(0, Feature::len);
    let waypoint_width = features.get(WAYPOINTS).map_or(0, Feature::len);
    let mut files = Vec::new();
    let mut index = 0usize;
    let mut start = 0;
    while start < columns.len() {
        let here = placement[start];
        let end = (start..columns.len())
            .find(|&e| placement[e] != here)
            .unwrap_or(columns.len());
        let mut groups = Vec::with_capacity(end - start);
        for (e, c) in columns.iter().enumerate().take(end).skip(start) {
            let n = c.frames();
            let arrays: Vec<ArrayRef> = vec![
                image_column(&c.pngs),
                f64_list(c.state.clone(), state_width),
                f64_list(c.ee_pose.clone(), 7),
                f32_list(c.waypoints.clone(), waypoint_width),
                bool_column(c.waypoints_valid.clone()),
                f64_list(c.action.clone(), 7),
                f32_column(c.timestamp.clone()),
                i64_column((0..n as i64).collect()),
                i64_column(vec![e as i64; n]),
                i64_column((index as i64..(index + n) as i64).collect()),
                i64_column(vec![c.task_index as i64; n]),
            ];
            index += n;
            let batch = RecordBatch::try_new(schema.clone(), arrays)
                .expect("the columns follow the schema built beside them");
            groups.push(batch);
        }
        let relative = chunk_file_path("data", here.0, here.1);
        write_parquet(
            &dir.join(&relative),
            &schema,
            &groups,
            vec![KeyValue::new("huggingface".to_string(), metadata.clone())],
        )?;
        files.push(relative);
        start = end;
    }
    Ok(files)
}

/// `meta/episodes/chunk-000/file-000.parquet`: LeRobot's per-episode columns
/// (`dataset_metadata.py`, `save_episode`), without its `stats/…` columns (LeRobot's reader
/// drops them on load, `io_utils.load_episodes`).
fn write_episode_rows(
    dir: &Path,
    episodes: &[Episode],
    columns: &[EpisodeColumns],
    placement: &[(usize, usize)],
    tasks: &[&str],
) -> Result<(), LeRobotError> {
    let mut task_lists = ListBuilder::new(StringBuilder::new());
    let (mut from, mut from_index, mut to_index) = (0i64, Vec::new(), Vec::new());
    for c in columns {
        task_lists.values().append_value(tasks[c.task_index]);
        task_lists.append(true);
        from_index.push(from);
        from += c.frames() as i64;
        to_index.push(from);
    }
    let n = episodes.len();
    let arrays: Vec<(&str, ArrayRef)> = vec![
        ("episode_index", i64_column((0..n as i64).collect())),
        ("tasks", Arc::new(task_lists.finish())),
        (
            "length",
            i64_column(columns.iter().map(|c| c.frames() as i64).collect()),
        ),
        (
            "data/chunk_index",
            i64_column(placement.iter().map(|p| p.0 as i64).collect()),
        ),
        (
            "data/file_index",
            i64_column(placement.iter().map(|p| p.1 as i64).collect()),
        ),
        ("dataset_from_index", i64_column(from_index)),
        ("dataset_to_index", i64_column(to_index)),
        ("meta/episodes/chunk_index", i64_column(vec![0; n])),
        ("meta/episodes/file_index", i64_column(vec![0; n])),
    ];
    let batch = RecordBatch::try_from_iter(arrays).expect("columns of equal length");
    write_parquet(
        &dir.join(chunk_file_path(EPISODES_DIR, 0, 0)),
        &batch.schema(),
        &[batch],
        Vec::new(),
    )
}

/// `meta/tasks.parquet` as pandas writes LeRobot's task frame: column `task_index`, the task
/// text as the frame's index `task` (LeRobot's `load_tasks` looks tasks up by that index, so
/// the `pandas` metadata naming it is needed).
fn write_tasks(dir: &Path, tasks: &[&str]) -> Result<(), LeRobotError> {
    let batch = RecordBatch::try_from_iter(vec![
        ("task_index", i64_column((0..tasks.len() as i64).collect())),
        ("task", string_column(tasks.to_vec())),
    ])
    .expect("columns of equal length");
    let pandas = json!({
        "index_columns": ["task"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode",
                "numpy_type": "object", "metadata": null},
        ],
        "creator": {"library": "gra-repro", "version": "1"},
        "pandas_version": "2.2.0",
    });
    write_parquet(
        &dir.join(TASKS_PATH),
        &batch.schema(),
        &[batch],
        vec![KeyValue::new("pandas".to_string(), pandas.to_string())],
    )
}

fn write_stats(
    dir: &Path,
    features: &Features,
    episodes: &[Episode],
    columns: &[EpisodeColumns],
) -> Result<(), LeRobotError> {
    let gather = |pick: &dyn Fn(&EpisodeColumns) -> Vec<f64>| -> Vec<f64> {
        columns.iter().flat_map(pick).collect()
    };
    let width = |name: &str| features.get(name).map_or(1, Feature::len);
    let mut index = 0i64;
    let mut frame_index = Vec::new();
    let mut episode_index = Vec::new();
    let mut global_index = Vec::new();
    for (e, c) in columns.iter().enumerate() {
        for t in 0..c.frames() {
            frame_index.push(t as f64);
            episode_index.push(e as f64);
            global_index.push(index as f64);
            index += 1;
        }
    }
    let numeric: Vec<(&str, Vec<f64>)> = vec![
        (STATE, gather(&|c| c.state.clone())),
        (EE_POSE, gather(&|c| c.ee_pose.clone())),
        (
            WAYPOINTS,
            gather(&|c| c.waypoints.iter().map(|&v| v as f64).collect()),
        ),
        (ACTION, gather(&|c| c.action.clone())),
        (
            TIMESTAMP,
            gather(&|c| c.timestamp.iter().map(|&v| v as f64).collect()),
        ),
        (FRAME_INDEX, frame_index),
        (EPISODE_INDEX, episode_index),
        (INDEX, global_index),
        (
            TASK_INDEX,
            gather(&|c| vec![c.task_index as f64; c.frames()]),
        ),
    ];
    let mut stats = serde_json::Map::new();
    let (image_name, _) = &features.0[0];
    let frames = episodes
        .iter()
        .flat_map(|e| e.steps.iter().map(|s| &s.image));
    stats.insert(image_name.clone(), image_stats(frames).to_json(true));
    for (name, values) in numeric {
        let s: FeatureStats = vector_stats(&values, width(name));
        stats.insert(name.to_string(), s.to_json(false));
    }
    write_text(dir, STATS_PATH, &pretty_json(&Value::Object(stats)))
}

fn write_extra(
    dir: &Path,
    episodes: &[Episode],
    waypoint_camera: &Camera,
    shape: &Shape,
    options: &ExportOptions,
) -> Result<(), LeRobotError> {
    let mut urdf: Vec<String> = Vec::new();
    let mut records = Vec::with_capacity(episodes.len());
    for (i, episode) in episodes.iter().enumerate() {
        let urdf_index =
            episode
                .urdf
                .as_ref()
                .map(|text| match urdf.iter().position(|u| u == text) {
                    Some(k) => k,
                    None => {
                        urdf.push(text.clone());
                        urdf.len() - 1
                    }
                });
        records.push(EpisodeRecord {
            episode_index: i,
            episode_id: episode.meta.episode_id.clone(),
            task: episode.meta.task.clone(),
            success: episode.meta.success,
            camera: CameraCalibration::from_camera(&options.camera_name, &episode.camera),
            urdf: urdf_index,
        });
    }
    let extra = GraReproExtra {
        format: EXTRA_FORMAT.to_string(),
        camera_name: options.camera_name.clone(),
        control_hz: shape.control_hz,
        waypoint_horizon: options.horizon,
        waypoint_camera: CameraCalibration::from_camera(&options.camera_name, waypoint_camera),
        urdf,
        episode: records,
    };
    let text = toml::to_string(&extra).map_err(|e| {
        LeRobotError::new(
            &dir.join(EXTRA_PATH),
            format!("does not serialize: {e}"),
            "report it",
        )
    })?;
    write_text(dir, EXTRA_PATH, &text)
}

fn pretty_json<T: serde::Serialize>(value: &T) -> String {
    let mut text = serde_json::to_string_pretty(value).expect("plain data serializes");
    text.push('\n');
    text
}

fn write_text(dir: &Path, relative: &str, text: &str) -> Result<(), LeRobotError> {
    let path = dir.join(relative);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| io_error(parent, &e))?;
    }
    std::fs::write(&path, text).map_err(|e| io_error(&path, &e))
}
