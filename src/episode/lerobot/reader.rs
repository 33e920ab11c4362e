//! Reads a LeRobot v3.0 dataset written by [`super::write_lerobot_dataset`] back into episodes.
//! Steps: `meta/info.json` (the version and the features), `meta/gra_repro.toml` (what LeRobot
//! has no field for), `meta/tasks.parquet`, the per-episode rows of `meta/episodes/`, then each
//! data file the chosen episodes live in (rows grouped by `episode_index`, in `frame_index`
//! order; frames decoded in parallel). Times come from `timestamp` snapped to the control clock
//! (t_k = round(k·10⁹/hz) ns, as the MCAP reader makes them), so steps on the clock come back
//! exactly. Every error names the file and says what to do.

use super::error::LeRobotError;
use super::extra::{EXTRA_FORMAT, GraReproExtra};
use super::info::LeRobotInfo;
use super::parquet_files::{Columns, read_parquet};
use super::*;
use crate::camera::Camera;
use crate::episode::frame_codec::decode_frame;
use crate::episode::{Episode, EpisodeMeta, EpisodeStep};
use arrow_array::Array;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use rayon::prelude::*;
use std::collections::BTreeMap;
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
}

const EXPORT_FIX: &str = "write the dataset with data.lerobot_export (docs/formats.md, \
                          \"LeRobot datasets\")";

fn read_info(dir: &Path) -> Result<LeRobotInfo, LeRobotError> {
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
                "cannot be read ({e}): the dataset lacks the control rate, episode ids and \
                 calibration gra-repro reads"
            ),
            EXPORT_FIX,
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

/// Checks that the features gra-repro reads are there with the right types; returns the state
/// width (joints + gripper).
fn check_features(dir: &Path, info: &LeRobotInfo, camera: &str) -> Result<usize, LeRobotError> {
    let path = dir.join(INFO_PATH);
    let want = |name: &str, dtypes: &[&str], len: Option<usize>| {
        let missing = || {
            let present: Vec<&str> = info.features.names().collect();
            LeRobotError::new(
                &path,
                format!("has no feature `{name}` (features: {})", present.join(", ")),
                EXPORT_FIX,
            )
        };
        let feature = info.features.get(name).ok_or_else(missing)?;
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
                EXPORT_FIX,
            ));
        }
        Ok(feature.len())
    };
    want(&image_feature(camera), &["image"], None)?;
    want(EE_POSE, &["float64", "float32"], Some(7))?;
    want(ACTION, &["float64", "float32"], Some(7))?;
    let state = want(STATE, &["float64", "float32"], None)?;
    if state == 0 {
        return Err(LeRobotError::new(
            &path,
            format!("feature `{STATE}` is empty: it must end with the gripper width"),
            EXPORT_FIX,
        ));
    }
    Ok(state)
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

/// The steps of every episode in one data file, by episode index.
fn read_data_file(
    path: &Path,
    image_name: &str,
    state_width: usize,
    control_hz: f64,
    wanted: &BTreeMap<usize, usize>,
) -> Result<BTreeMap<usize, Vec<EpisodeStep>>, LeRobotError> {
    let mut steps: BTreeMap<usize, Vec<(i64, EpisodeStep)>> = BTreeMap::new();
    for batch in read_parquet(path)? {
        let columns = Columns {
            batch: &batch,
            file: path,
        };
        let episode_index = columns.i64s(EPISODE_INDEX)?;
        let frame_index = columns.i64s(FRAME_INDEX)?;
        let timestamp = columns.f32s(TIMESTAMP)?;
        let state = columns.vectors(STATE, state_width)?;
        let pose = columns.vectors(EE_POSE, 7)?;
        let action = columns.vectors(ACTION, 7)?;
        let encoded = columns.images(image_name)?;
        let rows: Vec<usize> = (0..episode_index.len())
            .filter(|&r| wanted.contains_key(&(episode_index[r].max(0) as usize)))
            .collect();
        let images = rows
            .par_iter()
            .map(|&r| decode_frame(encoded[r]).map_err(|e| (r, e)))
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
            let s = &state[r * state_width..(r + 1) * state_width];
            let p = &pose[r * 7..(r + 1) * 7];
            let a = &action[r * 7..(r + 1) * 7];
            let rotation = UnitQuaternion::new_unchecked(Quaternion::new(p[6], p[3], p[4], p[5]));
            let step = EpisodeStep {
                time_ns: step_time_ns(timestamp[r], control_hz),
                image,
                joint_positions_rad: s[..state_width - 1].to_vec(),
                ee_pose: Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rotation),
                gripper_width_m: s[state_width - 1],
                action: std::array::from_fn(|i| a[i]),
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

/// Reads the first `limit` episodes of the dataset in `dir` (all when `None`).
pub fn read_lerobot_dataset(dir: &Path, limit: Option<usize>) -> Result<LeRobotRead, LeRobotError> {
    let info = read_info(dir)?;
    let extra = read_extra(dir)?;
    let extra_path = dir.join(EXTRA_PATH);
    let state_width = check_features(dir, &info, &extra.camera_name)?;
    let tasks = read_tasks(dir)?;
    let rows = read_episode_rows(dir, &tasks)?;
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
    let take = match limit {
        Some(n) if n > rows.len() => {
            return Err(LeRobotError::new(
                dir,
                format!("holds {} episodes but {n} were asked for", rows.len()),
                "lower `n_real`, or export more episodes",
            ));
        }
        Some(n) => n,
        None => rows.len(),
    };
    let waypoint_camera = (extra.waypoint_camera.to_camera_as_stored())
        .map_err(|e| LeRobotError::new(&extra_path, format!("waypoint_camera {e}"), EXPORT_FIX))?;
    // Episodes by data file, each file read once.
    let mut by_file: BTreeMap<(usize, usize), BTreeMap<usize, usize>> = BTreeMap::new();
    for (e, row) in rows.iter().enumerate().take(take) {
        by_file
            .entry(row.data_file)
            .or_default()
            .insert(e, row.length);
    }
    let image_name = image_feature(&extra.camera_name);
    let mut steps: BTreeMap<usize, Vec<EpisodeStep>> = BTreeMap::new();
    for (&(chunk, file), wanted) in &by_file {
        let path = dir.join(chunk_file_path("data", chunk, file));
        steps.extend(read_data_file(
            &path,
            &image_name,
            state_width,
            extra.control_hz,
            wanted,
        )?);
    }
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
