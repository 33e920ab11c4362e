//! Reads a LeRobot v3.0 dataset into episodes: one written by [`super::write_lerobot_dataset`]
//! back into the episodes it came from ([`read_lerobot_dataset`]), or any dataset (image or
//! video features) through a [`FeatureMapping`] and the recipe's camera and robot
//! ([`read_mapped_lerobot_dataset`]). Steps: `meta/info.json` (the version and the features),
//! `meta/gra_repro.toml` (what LeRobot has no field for; gra-repro's datasets only),
//! `meta/tasks.parquet`, the per-episode rows of `meta/episodes/`, then each data file the
//! chosen episodes live in (rows grouped by `episode_index`, in `frame_index`
//! order; frames decoded in parallel). Times come from `timestamp` snapped to the control clock
//! (t_k = round(k·10⁹/hz) ns, as the MCAP reader makes them), so steps on the clock come back
//! exactly. Every error names the file and says what to do.

use super::error::LeRobotError;
use super::extra::{EXTRA_FORMAT, GraReproExtra};
use super::info::LeRobotInfo;
use super::mapping::FeatureMapping;
use super::parquet_files::{Columns, read_parquet};
use super::video::decode_video_frames;
use super::*;
use crate::camera::Camera;
use crate::episode::recording::frame_codec::decode_frame;
use crate::episode::recording::mcap_reader::derive_actions;
use crate::episode::{Episode, EpisodeMeta, EpisodeStep};
use crate::image::RgbImage;
use crate::robot::Robot;
use arrow_array::Array;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A dataset read back.
#[derive(Clone, Debug)]
pub struct LeRobotRead {
    pub info: LeRobotInfo,
    pub extra: GraReproExtra,
    /// The camera `observation.waypoints` was computed with.
    pub waypoint_camera: Camera,
    pub episodes: Vec<Episode>,
}

/// One row of `meta/episodes/`.
struct EpisodeRow {
    length: usize,
    data_file: (usize, usize),
    task: String,
    /// Where the frames of a `video` feature are: (chunk, file) and the start time in it.
    video: Option<((usize, usize), f64)>,
}

const EXPORT_FIX: &str = "write the dataset with data.lerobot_export (docs/formats.md, \
                          \"LeRobot datasets\")";

/// `meta/info.json`, checked to be LeRobot v3.0.
pub fn read_info(dir: &Path) -> Result<LeRobotInfo, LeRobotError> {
    let path = dir.join(INFO_PATH);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        LeRobotError::new(
            &path,
            format!("cannot be read ({e}): the folder is not a LeRobot dataset"),
            "point the input at the dataset's root folder, the one holding `meta/` and `data/`",
        )
    })?;
    let info: LeRobotInfo = serde_json::from_str(&text).map_err(|e| {
        LeRobotError::new(
            &path,
            format!("is not LeRobot's info.json: {e}"),
            EXPORT_FIX,
        )
    })?;
    if info.codebase_version != CODEBASE_VERSION {
        let fix = if info.codebase_version.starts_with("v2") {
            "convert it to v3.0 with LeRobot: `python -m lerobot.scripts.convert_dataset_v21_to_v30 \
             --repo-id=<repo>`"
        } else {
            "this reader reads LeRobot's v3.0 format: convert the dataset with LeRobot"
        };
        return Err(LeRobotError::new(
            &path,
            format!(
                "codebase_version is `{}`, not `{CODEBASE_VERSION}`",
                info.codebase_version
            ),
            fix,
        ));
    }
    Ok(info)
}

fn read_extra(dir: &Path) -> Result<GraReproExtra, LeRobotError> {
    let path = dir.join(EXTRA_PATH);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        LeRobotError::new(
            &path,
            format!(
                "cannot be read ({e}): the dataset was not written by gra-repro, so the control \
                 rate, episode ids and calibration are not in it"
            ),
            "map its features in the node's `features` (image, state, …) and connect the \
             `camera` (and the `robot` for FK); docs/formats.md, \"LeRobot datasets\"",
        )
    })?;
    let extra: GraReproExtra = toml::from_str(&text)
        .map_err(|e| LeRobotError::new(&path, format!("does not parse: {e}"), EXPORT_FIX))?;
    if extra.format != EXTRA_FORMAT {
        return Err(LeRobotError::new(
            &path,
            format!("format is `{}`, not `{EXTRA_FORMAT}`", extra.format),
            "export the dataset again with this version of gra-repro",
        ));
    }
    Ok(extra)
}

/// Feature `name` of `info.json`, checked to be one of `dtypes` (with `len` values per frame
/// when given); the error lists the features there are.
fn feature<'a>(
    dir: &Path,
    info: &'a LeRobotInfo,
    name: &str,
    dtypes: &[&str],
    len: Option<usize>,
    fix: &str,
) -> Result<&'a super::Feature, LeRobotError> {
    let path = dir.join(INFO_PATH);
    let Some(feature) = info.features.get(name) else {
        let present: Vec<&str> = info.features.names().collect();
        return Err(LeRobotError::new(
            &path,
            format!("has no feature `{name}` (features: {})", present.join(", ")),
            fix,
        ));
    };
    if feature.dtype == "video" && !dtypes.contains(&"video") {
        return Err(LeRobotError::new(
            &path,
            format!("feature `{name}` is a `video` (frames in MP4 files under `videos/`)"),
            "gra-repro's own datasets hold images; read a dataset with video features through \
             the node's `features` mapping",
        ));
    }
    if !dtypes.contains(&feature.dtype.as_str()) || len.is_some_and(|l| feature.len() != l) {
        return Err(LeRobotError::new(
            &path,
            format!(
                "feature `{name}` is {} {:?}, not {}{}",
                feature.dtype,
                feature.shape,
                dtypes.join(" or "),
                len.map_or(String::new(), |l| format!(" [{l}]"))
            ),
            fix,
        ));
    }
    Ok(feature)
}

const FLOATS: &[&str] = &["float64", "float32"];

/// The columns to read and how a frame's values become a step, checked against `info.json`.
struct Layout<'a> {
    mapping: &'a FeatureMapping,
    state_width: usize,
    joints: usize,
    gripper_index: usize,
    /// A `video` image feature's frame size (width, height); `None` for `image`.
    video: Option<(u32, u32)>,
}

impl<'a> Layout<'a> {
    /// `image_dtypes`: `image`, and `video` where videos are read.
    fn new(
        dir: &Path,
        info: &LeRobotInfo,
        mapping: &'a FeatureMapping,
        joints: usize,
        image_dtypes: &[&str],
        fix: &str,
    ) -> Result<Self, LeRobotError> {
        let path = dir.join(INFO_PATH);
        let image = feature(dir, info, &mapping.image, image_dtypes, None, fix)?;
        let video = match (image.dtype.as_str(), image.shape.as_slice()) {
            ("video", &[height, width, 3]) => Some((width as u32, height as u32)),
            ("video", shape) => {
                return Err(LeRobotError::new(
                    &path,
                    format!(
                        "video feature `{}` has shape {shape:?}, not [height, width, 3]",
                        mapping.image
                    ),
                    fix,
                ));
            }
            _ => None,
        };
        let state_width = feature(dir, info, &mapping.state, FLOATS, None, fix)?.len();
        let gripper_index = mapping.gripper.index.unwrap_or(joints);
        if joints == 0 || joints > state_width || gripper_index >= state_width {
            return Err(LeRobotError::new(
                &path,
                format!(
                    "feature `{}` holds {state_width} values: not {joints} arm joints and a \
                     gripper value at index {gripper_index}",
                    mapping.state
                ),
                "set `joints` and `gripper.index` of the node's `features` to where the values \
                 are in the state vector",
            ));
        }
        for name in [&mapping.ee_pose, &mapping.action].into_iter().flatten() {
            feature(dir, info, name, FLOATS, Some(7), fix)?;
        }
        Ok(Self {
            mapping,
            state_width,
            joints,
            gripper_index,
            video,
        })
    }
}

/// Task texts by `task_index`.
fn read_tasks(dir: &Path) -> Result<BTreeMap<i64, String>, LeRobotError> {
    let path = dir.join(TASKS_PATH);
    let mut tasks = BTreeMap::new();
    for batch in read_parquet(&path)? {
        let columns = Columns {
            batch: &batch,
            file: &path,
        };
        let indices = columns.i64s("task_index")?;
        let texts = columns.strings("task")?;
        tasks.extend(indices.into_iter().zip(texts));
    }
    Ok(tasks)
}

/// The per-episode rows, in `episode_index` order (files sorted by name, as LeRobot globs).
fn read_episode_rows(
    dir: &Path,
    tasks: &BTreeMap<i64, String>,
    video_key: Option<&str>,
) -> Result<Vec<EpisodeRow>, LeRobotError> {
    let root = dir.join(EPISODES_DIR);
    let mut files: Vec<PathBuf> = Vec::new();
    for chunk in sorted_dir(&root)? {
        files.extend(
            sorted_dir(&chunk)?
                .into_iter()
                .filter(|p| p.extension().is_some_and(|e| e == "parquet")),
        );
    }
    if files.is_empty() {
        return Err(LeRobotError::new(
            &root,
            "holds no `chunk-*/file-*.parquet`",
            EXPORT_FIX,
        ));
    }
    let mut rows: Vec<(i64, EpisodeRow)> = Vec::new();
    for file in &files {
        for batch in read_parquet(file)? {
            let columns = Columns {
                batch: &batch,
                file,
            };
            let index = columns.i64s("episode_index")?;
            let length = columns.i64s("length")?;
            let chunk = columns.i64s("data/chunk_index")?;
            let file_index = columns.i64s("data/file_index")?;
            let video = match video_key {
                Some(key) => Some((
                    columns.i64s(&format!("videos/{key}/chunk_index"))?,
                    columns.i64s(&format!("videos/{key}/file_index"))?,
                    columns.f64s(&format!("videos/{key}/from_timestamp"))?,
                )),
                None => None,
            };
            // The task of an episode: the first of its `tasks` list, found by text.
            let task_lists = columns.column("tasks")?;
            let task_texts = arrow_array::cast::AsArray::as_list_opt::<i32>(task_lists.as_ref())
                .ok_or_else(|| {
                    LeRobotError::new(file, "column `tasks` is not a list of strings", EXPORT_FIX)
                })?;
            for r in 0..index.len() {
                let list = task_texts.value(r);
                let text = arrow_array::cast::AsArray::as_string_opt::<i32>(list.as_ref())
                    .and_then(|s| (!s.is_empty()).then(|| s.value(0).to_string()))
                    .ok_or_else(|| {
                        LeRobotError::new(
                            file,
                            format!("episode {} has no task", index[r]),
                            EXPORT_FIX,
                        )
                    })?;
                if !tasks.values().any(|t| *t == text) {
                    return Err(LeRobotError::new(
                        file,
                        format!(
                            "episode {} names task `{text}`, which `{TASKS_PATH}` lacks",
                            index[r]
                        ),
                        "copy the whole dataset folder",
                    ));
                }
                let row = EpisodeRow {
                    length: length[r].max(0) as usize,
                    data_file: (chunk[r].max(0) as usize, file_index[r].max(0) as usize),
                    task: text,
                    video: (video.as_ref()).map(|(c, f, from)| {
                        ((c[r].max(0) as usize, f[r].max(0) as usize), from[r])
                    }),
                };
                rows.push((index[r], row));
            }
        }
    }
    rows.sort_by_key(|(i, _)| *i);
    for (expected, (index, _)) in rows.iter().enumerate() {
        if *index != expected as i64 {
            return Err(LeRobotError::new(
                &root,
                format!(
                    "episode indices run {:?}…, not 0, 1, 2, …",
                    rows.iter().map(|r| r.0).take(5).collect::<Vec<_>>()
                ),
                "copy the whole dataset folder",
            ));
        }
    }
    Ok(rows.into_iter().map(|(_, row)| row).collect())
}

fn sorted_dir(dir: &Path) -> Result<Vec<PathBuf>, LeRobotError> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| LeRobotError::new(dir, e.to_string(), EXPORT_FIX))?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .collect();
    paths.sort();
    Ok(paths)
}

/// t_k of the control clock nearest `timestamp_s` (within 1 ms), else the timestamp itself.
fn step_time_ns(timestamp_s: f32, control_hz: f64) -> u64 {
    let seconds = timestamp_s as f64;
    let period_ns = 1e9 / control_hz;
    let k = (seconds * control_hz).round();
    let tick = (k * period_ns).round();
    if (tick - seconds * 1e9).abs() <= 1e6 {
        tick.max(0.0) as u64
    } else {
        (seconds * 1e9).round().max(0.0) as u64
    }
}

/// The steps of every episode in one data file, by episode index. Without an EE pose or action
/// feature those fields are left at identity and zero, for the caller to derive.
fn read_data_file(
    path: &Path,
    layout: &Layout<'_>,
    control_hz: f64,
    wanted: &BTreeMap<usize, usize>,
) -> Result<BTreeMap<usize, Vec<EpisodeStep>>, LeRobotError> {
    let mapping = layout.mapping;
    let image_name = mapping.image.as_str();
    let mut steps: BTreeMap<usize, Vec<(i64, EpisodeStep)>> = BTreeMap::new();
    for batch in read_parquet(path)? {
        let columns = Columns {
            batch: &batch,
            file: path,
        };
        let episode_index = columns.i64s(EPISODE_INDEX)?;
        let frame_index = columns.i64s(FRAME_INDEX)?;
        let timestamp = columns.f32s(TIMESTAMP)?;
        let width = layout.state_width;
        let state = columns.vectors(&mapping.state, width)?;
        let seven = |name: &Option<String>| name.as_ref().map(|n| columns.vectors(n, 7));
        let pose = seven(&mapping.ee_pose).transpose()?;
        let action = seven(&mapping.action).transpose()?;
        let encoded = match layout.video {
            Some(_) => None,
            None => Some(columns.images(image_name)?),
        };
        let rows: Vec<usize> = (0..episode_index.len())
            .filter(|&r| wanted.contains_key(&(episode_index[r].max(0) as usize)))
            .collect();
        // A video feature's frames come from its MP4 files afterwards (`video_frames`).
        let images = rows
            .par_iter()
            .map(|&r| match &encoded {
                Some(encoded) => decode_frame(encoded[r]).map_err(|e| (r, e)),
                None => Ok(RgbImage {
                    width: 0,
                    height: 0,
                    data: Vec::new(),
                }),
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|(r, e)| {
                LeRobotError::new(
                    path,
                    format!(
                        "episode {} frame {}: `{image_name}` does not decode: {e}",
                        episode_index[r], frame_index[r]
                    ),
                    "the file is damaged: copy the dataset again, or export it again",
                )
            })?;
        for (&r, image) in rows.iter().zip(images) {
            let s = &state[r * width..(r + 1) * width];
            let ee_pose = match &pose {
                Some(pose) => {
                    let p = &pose[r * 7..(r + 1) * 7];
                    let q = Quaternion::new(p[6], p[3], p[4], p[5]);
                    let translation = Translation3::new(p[0], p[1], p[2]);
                    Isometry3::from_parts(translation, UnitQuaternion::new_unchecked(q))
                }
                None => Isometry3::identity(),
            };
            let step = EpisodeStep {
                time_ns: step_time_ns(timestamp[r], control_hz),
                image,
                joint_positions_rad: s[..layout.joints].to_vec(),
                ee_pose,
                gripper_width_m: mapping.width_m(s[layout.gripper_index]),
                action: match &action {
                    Some(a) => std::array::from_fn(|i| a[r * 7 + i]),
                    None => [0.0; 7],
                },
            };
            (steps.entry(episode_index[r] as usize).or_default()).push((frame_index[r], step));
        }
    }
    let mut ordered = BTreeMap::new();
    for (&episode, &length) in wanted {
        let mut frames = steps.remove(&episode).unwrap_or_default();
        frames.sort_by_key(|(f, _)| *f);
        let indices: Vec<i64> = frames.iter().map(|(f, _)| *f).collect();
        if indices.len() != length || indices.iter().enumerate().any(|(i, &f)| f != i as i64) {
            return Err(LeRobotError::new(
                path,
                format!(
                    "episode {episode} has {} frames with frame_index {}…, but `{EPISODES_DIR}` \
                     says {length} frames 0…{}",
                    indices.len(),
                    indices.first().map_or("none".into(), |f| f.to_string()),
                    length.saturating_sub(1)
                ),
                "copy the whole dataset folder (a data file and the metadata disagree)",
            ));
        }
        ordered.insert(episode, frames.into_iter().map(|(_, s)| s).collect());
    }
    Ok(ordered)
}

/// Fills the frames of a `video` feature: episode e's step k shows the frame at
/// `from_timestamp` + t_k of its video file, frame round(that · fps); each file decoded once.
fn video_frames(
    dir: &Path,
    info: &LeRobotInfo,
    key: &str,
    (width, height): (u32, u32),
    rows: &[EpisodeRow],
    steps: &mut BTreeMap<usize, Vec<EpisodeStep>>,
) -> Result<(), LeRobotError> {
    if info.video_path.as_deref() != Some(VIDEO_PATH_TEMPLATE) {
        return Err(LeRobotError::new(
            &dir.join(INFO_PATH),
            format!(
                "video_path is {:?}, not LeRobot's `{VIDEO_PATH_TEMPLATE}`",
                info.video_path
            ),
            "convert the dataset to LeRobot's v3.0 layout with LeRobot",
        ));
    }
    let fps = f64::from(info.fps);
    let frame_of =
        |from: f64, step: &EpisodeStep| ((from + step.time_ns as f64 / 1e9) * fps).round() as usize;
    // Per video file: the frames wanted and the episodes (with their start) that show them.
    type FileUse = (BTreeSet<usize>, Vec<(usize, f64)>);
    let mut by_file: BTreeMap<(usize, usize), FileUse> = BTreeMap::new();
    for (e, row) in rows.iter().enumerate() {
        let (file, from) = row.video.expect("video rows carry their file");
        let (wanted, episodes) = by_file.entry(file).or_default();
        wanted.extend(
            steps
                .get(&e)
                .into_iter()
                .flatten()
                .map(|s| frame_of(from, s)),
        );
        episodes.push((e, from));
    }
    for (&(chunk, file), (wanted, episodes)) in &by_file {
        let path = dir.join(format!("videos/{key}/chunk-{chunk:03}/file-{file:03}.mp4"));
        let frames = decode_video_frames(&path, wanted, width, height)?;
        for &(e, from) in episodes {
            for step in steps.get_mut(&e).into_iter().flatten() {
                step.image = frames[&frame_of(from, step)].clone();
            }
        }
    }
    Ok(())
}

/// The episode rows to read: the first `limit` (all when `None`).
fn take_rows(dir: &Path, rows: usize, limit: Option<usize>) -> Result<usize, LeRobotError> {
    match limit {
        Some(n) if n > rows => Err(LeRobotError::new(
            dir,
            format!("holds {rows} episodes but {n} were asked for"),
            "lower `n_real`, or add episodes to the dataset",
        )),
        Some(n) => Ok(n),
        None => Ok(rows),
    }
}

/// The steps of the first `take` episodes of `rows`, each data file read once.
fn read_steps(
    dir: &Path,
    rows: &[EpisodeRow],
    take: usize,
    layout: &Layout<'_>,
    control_hz: f64,
) -> Result<BTreeMap<usize, Vec<EpisodeStep>>, LeRobotError> {
    let mut by_file: BTreeMap<(usize, usize), BTreeMap<usize, usize>> = BTreeMap::new();
    for (e, row) in rows.iter().enumerate().take(take) {
        by_file
            .entry(row.data_file)
            .or_default()
            .insert(e, row.length);
    }
    let mut steps = BTreeMap::new();
    for (&(chunk, file), wanted) in &by_file {
        let path = dir.join(chunk_file_path("data", chunk, file));
        steps.extend(read_data_file(&path, layout, control_hz, wanted)?);
    }
    Ok(steps)
}

/// Reads the first `limit` episodes (all when `None`) of a dataset gra-repro wrote (with
/// `meta/gra_repro.toml`), giving back the episodes it was written from.
pub fn read_lerobot_dataset(dir: &Path, limit: Option<usize>) -> Result<LeRobotRead, LeRobotError> {
    let info = read_info(dir)?;
    let extra = read_extra(dir)?;
    let extra_path = dir.join(EXTRA_PATH);
    let state_width = feature(dir, &info, STATE, FLOATS, None, EXPORT_FIX)?.len();
    let mapping = FeatureMapping::gra_layout(&extra.camera_name, state_width);
    let joints = state_width.max(1) - 1;
    let layout = Layout::new(dir, &info, &mapping, joints, &["image"], EXPORT_FIX)?;
    let tasks = read_tasks(dir)?;
    let rows = read_episode_rows(dir, &tasks, None)?;
    if rows.len() != extra.episode.len() || rows.len() != info.total_episodes {
        return Err(LeRobotError::new(
            &extra_path,
            format!(
                "describes {} episodes; `{INFO_PATH}` says {} and `{EPISODES_DIR}` holds {}",
                extra.episode.len(),
                info.total_episodes,
                rows.len()
            ),
            "copy the whole dataset folder, or export it again",
        ));
    }
    let take = take_rows(dir, rows.len(), limit)?;
    let waypoint_camera = (extra.waypoint_camera.to_camera_as_stored())
        .map_err(|e| LeRobotError::new(&extra_path, format!("waypoint_camera {e}"), EXPORT_FIX))?;
    let mut steps = read_steps(dir, &rows, take, &layout, extra.control_hz)?;
    let mut episodes = Vec::with_capacity(take);
    for (e, row) in rows.into_iter().enumerate().take(take) {
        let record = &extra.episode[e];
        let camera = (record.camera.to_camera_as_stored()).map_err(|detail| {
            LeRobotError::new(
                &extra_path,
                format!("episode {e}: camera {detail}"),
                EXPORT_FIX,
            )
        })?;
        let urdf = match record.urdf {
            Some(k) => Some(extra.urdf.get(k).cloned().ok_or_else(|| {
                LeRobotError::new(&extra_path, format!("episode {e}: no urdf {k}"), EXPORT_FIX)
            })?),
            None => None,
        };
        episodes.push(Episode {
            meta: EpisodeMeta {
                task: record.task.clone(),
                instruction: row.task,
                episode_id: record.episode_id.clone(),
                success: record.success,
            },
            camera,
            urdf,
            control_hz: extra.control_hz,
            steps: steps.remove(&e).unwrap_or_default(),
        });
    }
    Ok(LeRobotRead {
        info,
        extra,
        waypoint_camera,
        episodes,
    })
}

/// What a dataset without `meta/gra_repro.toml` takes from the recipe.
pub struct MappedSetup<'a> {
    pub mapping: &'a FeatureMapping,
    /// The calibrated camera the frames were taken with.
    pub camera: &'a Camera,
    /// The robot (and its URDF text): the joint count and FK when there is no EE pose feature.
    pub robot: Option<(&'a Robot, &'a str)>,
    /// The task identifier of every episode (LeRobot's task is the instruction text).
    pub task: &'a str,
}

const MAPPING_FIX: &str = "map the dataset's features in the node's `features` (docs/formats.md, \
                           \"LeRobot datasets\")";

/// Reads the first `limit` episodes (all when `None`) of any LeRobot v3.0 dataset, its frames
/// an image or a video feature (`super::video`), by `setup.mapping`: the control rate is
/// `fps`, the instruction the episode's task, the id `episode_NNNNNN`, success true (a dataset
/// of demonstrations). The EE pose comes from FK of the joints and the actions as the paper's
/// Δa of consecutive EE poses when the mapping names no such feature.
pub fn read_mapped_lerobot_dataset(
    dir: &Path,
    limit: Option<usize>,
    setup: &MappedSetup<'_>,
) -> Result<Vec<Episode>, LeRobotError> {
    let info = read_info(dir)?;
    let info_path = dir.join(INFO_PATH);
    let mapping = setup.mapping;
    let chain = match setup.robot {
        Some((robot, _)) => Some(robot.chain(robot.default_tip_link()).map_err(|e| {
            LeRobotError::new(
                &info_path,
                format!("the robot has no arm chain: {e}"),
                MAPPING_FIX,
            )
        })?),
        None => None,
    };
    if mapping.ee_pose.is_none() && chain.is_none() {
        return Err(LeRobotError::new(
            &info_path,
            "the mapping names no `ee_pose` feature and FK cannot replace it: no robot",
            "connect the robot's URDF to input `robot`, or map `ee_pose` in `features`",
        ));
    }
    let Some(joints) = mapping.joints.or(chain.as_ref().map(|c| c.dof())) else {
        return Err(LeRobotError::new(
            &info_path,
            format!(
                "how many values of `{}` are arm joints is not known",
                mapping.state
            ),
            "set `joints = N` in the node's `features`, or connect input `robot`",
        ));
    };
    if let Some(chain) = chain.as_ref().filter(|c| c.dof() != joints) {
        return Err(LeRobotError::new(
            &info_path,
            format!(
                "`joints = {joints}`, but the robot's chain to `{}` has {} joints ({})",
                chain.tip_link,
                chain.dof(),
                chain.variable_names.join(", ")
            ),
            "connect the URDF of the robot that recorded the dataset, or fix `joints`",
        ));
    }
    let layout = Layout::new(
        dir,
        &info,
        mapping,
        joints,
        &["image", "video"],
        MAPPING_FIX,
    )?;
    let tasks = read_tasks(dir)?;
    let video_key = layout.video.map(|_| mapping.image.as_str());
    let rows = read_episode_rows(dir, &tasks, video_key)?;
    let take = take_rows(dir, rows.len(), limit)?;
    let control_hz = f64::from(info.fps);
    let mut steps = read_steps(dir, &rows, take, &layout, control_hz)?;
    if let Some(size) = layout.video {
        video_frames(dir, &info, &mapping.image, size, &rows[..take], &mut steps)?;
    }
    let (width, height) = (setup.camera.width, setup.camera.height);
    let mut episodes = Vec::with_capacity(take);
    for (e, row) in rows.into_iter().enumerate().take(take) {
        let mut steps = steps.remove(&e).unwrap_or_default();
        // Frames may be a scaled copy of the calibrated image (as a recording may), not
        // another shape: that would be another camera.
        let aspect = |w: u32, h: u32| f64::from(w) / f64::from(h.max(1));
        let other_shape = |s: &&EpisodeStep| {
            (aspect(s.image.width, s.image.height) / aspect(width, height) - 1.0).abs() > 0.02
        };
        if let Some(step) = steps.iter().find(other_shape) {
            return Err(LeRobotError::new(
                dir,
                format!(
                    "episode {e}: `{}` frames are {}×{}, not the shape of the camera's \
                     {width}×{height} image",
                    mapping.image, step.image.width, step.image.height
                ),
                "connect the calibration of the camera that recorded this feature",
            ));
        }
        if mapping.ee_pose.is_none() {
            let chain = chain.as_ref().expect("checked above: FK needs the robot");
            for step in &mut steps {
                step.ee_pose = chain.fk_unchecked(&step.joint_positions_rad);
            }
        }
        if mapping.action.is_none() && !steps.is_empty() {
            derive_actions(&mut steps, mapping.gripper_open_above_m);
        }
        episodes.push(Episode {
            meta: EpisodeMeta {
                task: setup.task.to_string(),
                instruction: row.task,
                episode_id: format!("episode_{e:06}"),
                success: true,
            },
            camera: setup.camera.clone(),
            urdf: setup.robot.map(|(_, urdf)| urdf.to_string()),
            control_hz,
            steps,
        });
    }
    Ok(episodes)
}
