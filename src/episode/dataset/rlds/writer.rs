//! Writes episodes as a TFDS dataset of RLDS episodes (layout in the module doc of `super`).
//! Steps: check the options and that the episodes share one shape; per episode, resize the
//! frames if asked and encode them as PNG (in parallel), gather the step features and encode
//! the episode's `tf.train.Example`; append it to the current shard, opening a new one once a
//! shard would pass `shard_mb`; name the shards once their number is known; write
//! `features.json` and `dataset_info.json`. Same episodes and options, same bytes.

use super::error::RldsError;
use super::example::{Feature, encode_example};
use super::features::{FeatureShape, feature_specs, features_json};
use super::tfrecord::{FRAMING_BYTES, write_record};
use super::{DATASET_INFO_FILE, FEATURES_FILE, SPLIT, shard_file_name};
use crate::camera::Camera;
use crate::episode::Episode;
use crate::episode::dataset::frame_resize::resize_area;
use crate::geometry::{project_path, waypoints_from_normalized};
use nalgebra::Point3;
use rayon::prelude::*;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// How the dataset is written.
#[derive(Clone, Debug, PartialEq)]
pub struct RldsOptions {
    /// The dataset's name (`tfds.builder(name)`, OpenVLA-OFT's `--dataset_name`).
    pub name: String,
    /// Its version, `MAJOR.MINOR.PATCH`.
    pub version: String,
    /// `(width, height)` the frames are resized to (area averaging; downscaling only), or
    /// `None` for the recorded resolution.
    pub image_size: Option<(u32, u32)>,
    /// K of `observation/waypoints`.
    pub horizon: usize,
    /// A shard is closed before it would pass this many MiB (it always holds one episode).
    pub shard_mb: usize,
}

/// What was written.
#[derive(Clone, Debug, PartialEq)]
pub struct RldsSummary {
    pub episodes: usize,
    pub steps: usize,
    /// The shard files, relative to the version folder, and the episodes each holds.
    pub shards: Vec<(String, usize)>,
    /// The serialized examples' bytes (`numBytes` of the split).
    pub num_bytes: u64,
}

/// The folder `tfds.builder_from_directory` opens: `<dir>/<name>/<version>`.
pub fn version_dir(dir: &Path, options: &RldsOptions) -> PathBuf {
    dir.join(&options.name).join(&options.version)
}

/// Whether `name` is a TFDS dataset name (snake case: `tfds.builder` looks it up as such).
pub fn is_dataset_name(name: &str) -> bool {
    let mut chars = name.chars();
    chars.next().is_some_and(|c| c.is_ascii_lowercase())
        && chars.all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
}

/// Whether `version` is `MAJOR.MINOR.PATCH` (`tfds.core.Version`).
pub fn is_version(version: &str) -> bool {
    let parts: Vec<&str> = version.split('.').collect();
    parts.len() == 3
        && (parts.iter())
            .all(|p| !p.is_empty() && p.len() <= 9 && p.bytes().all(|b| b.is_ascii_digit()))
}

/// What is wrong with one option: the field (as the op's parameter is named), what, the fix.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OptionProblem {
    pub field: &'static str,
    pub detail: String,
    pub fix: String,
}

impl RldsOptions {
    /// The first option that cannot be written, if any (the op checks it at plan time).
    pub fn problem(&self) -> Option<OptionProblem> {
        let problem = |field, detail: String, fix: &str| {
            Some(OptionProblem {
                field,
                detail,
                fix: fix.to_string(),
            })
        };
        if !is_dataset_name(&self.name) {
            return problem(
                "name",
                format!("`{}` is not a TFDS dataset name", self.name),
                "use lower-case letters, digits and `_`, starting with a letter, e.g. \
                 `gra_cube_pad_real`",
            );
        }
        if !is_version(&self.version) {
            return problem(
                "version",
                format!("version `{}` is not MAJOR.MINOR.PATCH", self.version),
                "write it like `1.0.0`",
            );
        }
        if self.horizon == 0 {
            return problem(
                "horizon",
                "the waypoint horizon K must be at least 1".into(),
                "use the paper's 8",
            );
        }
        if self.shard_mb == 0 {
            return problem(
                "shard_mb",
                "must be at least 1".into(),
                "use 256, the default",
            );
        }
        if self.image_size.is_some_and(|(w, h)| w == 0 || h == 0) {
            return problem(
                "image_size",
                "a width or height of 0 pixels".into(),
                "give [width, height] of at least 1 pixel, or null for the recorded size",
            );
        }
        None
    }
}

fn check_options(dir: &Path, options: &RldsOptions) -> Result<(), RldsError> {
    match options.problem() {
        Some(p) => Err(RldsError::new(
            dir,
            format!("{}: {}", p.field, p.detail),
            p.fix,
        )),
        None => Ok(()),
    }
}

/// The shape every episode must share, taken from the first.
fn check_shape(
    dir: &Path,
    episodes: &[Episode],
    options: &RldsOptions,
) -> Result<FeatureShape, RldsError> {
    let refuse = |detail: String, fix: &str| RldsError::new(dir, detail, fix);
    let first = episodes
        .first()
        .ok_or_else(|| refuse("no episode to write".into(), "give at least one episode"))?;
    let step = first.steps.first().ok_or_else(|| {
        refuse(
            format!("episode `{}` has no step", first.meta.episode_id),
            "leave empty episodes out",
        )
    })?;
    let recorded = (step.image.width, step.image.height);
    let (width, height) = options.image_size.unwrap_or(recorded);
    if width > recorded.0 || height > recorded.1 {
        return Err(refuse(
            format!(
                "image_size {width}×{height} is larger than the recorded {}×{}",
                recorded.0, recorded.1
            ),
            "frames are only downscaled: give at most the recorded size, or null for it",
        ));
    }
    let joints = step.joint_positions_rad.len();
    for episode in episodes {
        let id = &episode.meta.episode_id;
        if episode.steps.is_empty() {
            return Err(refuse(
                format!("episode `{id}` has no step"),
                "leave empty episodes out",
            ));
        }
        for (t, step) in episode.steps.iter().enumerate() {
            if (step.image.width, step.image.height) != recorded {
                return Err(refuse(
                    format!(
                        "episode `{id}` step {t}: frame {}×{}, the first episode's {}×{}",
                        step.image.width, step.image.height, recorded.0, recorded.1
                    ),
                    "a TFDS image feature has one shape: record every episode at one resolution",
                ));
            }
            if step.joint_positions_rad.len() != joints {
                return Err(refuse(
                    format!(
                        "episode `{id}` step {t}: {} joint positions, the first step {joints}",
                        step.joint_positions_rad.len()
                    ),
                    "every step must carry the same arm joints",
                ));
            }
        }
    }
    Ok(FeatureShape {
        height,
        width,
        joints,
        horizon: options.horizon,
    })
}

/// The robot state of a step: EE position and roll-pitch-yaw (nalgebra's `euler_angles`, the
/// convention of the actions), then the two fingers at half the opening each.
pub fn step_state(step: &crate::episode::EpisodeStep) -> [f64; 8] {
    let t = step.ee_pose.translation.vector;
    let (roll, pitch, yaw) = step.ee_pose.rotation.euler_angles();
    let finger = step.gripper_width_m / 2.0;
    [t.x, t.y, t.z, roll, pitch, yaw, finger, finger]
}

/// One episode's features, flattened as TFDS stores them.
fn episode_features(
    episode: &Episode,
    camera: &Camera,
    shape: &FeatureShape,
) -> Result<BTreeMap<String, Feature>, String> {
    let steps = &episode.steps;
    let n = steps.len();
    let pngs = (steps.par_iter())
        .map(|s| {
            let resized;
            let image = if (s.image.width, s.image.height) == (shape.width, shape.height) {
                &s.image
            } else {
                resized = resize_area(&s.image, shape.width, shape.height);
                &resized
            };
            image.to_png().map_err(|e| format!("PNG encoding: {e}"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let positions: Vec<Point3<f64>> = (steps.iter())
        .map(|s| s.ee_pose.translation.vector.into())
        .collect();
    let waypoints = waypoints_from_normalized(&project_path(&positions, camera), shape.horizon)
        .map_err(|e| e.to_string())?;
    let floats = |values: &mut dyn Iterator<Item = f64>| -> Feature {
        Feature::Float(values.map(|v| v as f32).collect())
    };
    let flags =
        |pick: &dyn Fn(usize) -> bool| Feature::Int64((0..n).map(|t| pick(t) as i64).collect());
    let text = |s: &str| Feature::Bytes(vec![s.as_bytes().to_vec()]);
    let last_reward = if episode.meta.success { 1.0 } else { 0.0 };
    let f = |name: &str, feature: Feature| (name.to_string(), feature);
    Ok(BTreeMap::from([
        f(
            "episode_metadata/episode_id",
            text(&episode.meta.episode_id),
        ),
        f(
            "episode_metadata/success",
            Feature::Int64(vec![episode.meta.success as i64]),
        ),
        f("episode_metadata/task", text(&episode.meta.task)),
        f(
            "steps/action",
            floats(&mut steps.iter().flat_map(|s| s.action)),
        ),
        f("steps/discount", Feature::Float(vec![1.0; n])),
        f("steps/is_first", flags(&|t| t == 0)),
        f("steps/is_last", flags(&|t| t + 1 == n)),
        f("steps/is_terminal", flags(&|t| t + 1 == n)),
        f(
            "steps/language_instruction",
            Feature::Bytes(vec![episode.meta.instruction.as_bytes().to_vec(); n]),
        ),
        f("steps/observation/image", Feature::Bytes(pngs)),
        f(
            "steps/observation/joint_state",
            floats(
                &mut steps
                    .iter()
                    .flat_map(|s| s.joint_positions_rad.iter().copied()),
            ),
        ),
        f(
            "steps/observation/state",
            floats(&mut steps.iter().flat_map(step_state)),
        ),
        f(
            "steps/observation/waypoints",
            floats(&mut waypoints.targets.iter().flatten().copied()),
        ),
        f(
            "steps/observation/waypoints_valid",
            flags(&|t| waypoints.valid[t]),
        ),
        f(
            "steps/reward",
            Feature::Float(
                (0..n)
                    .map(|t| if t + 1 == n { last_reward } else { 0.0 })
                    .collect(),
            ),
        ),
    ]))
}

/// Shards being written: temporary files, named once their number is known.
struct Shards {
    dir: PathBuf,
    limit: u64,
    /// Temporary path, episodes, bytes of each shard so far.
    written: Vec<(PathBuf, usize, u64)>,
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl Shards {
    fn add(&mut self, record: &[u8]) -> Result<(), RldsError> {
        let size = (record.len() + FRAMING_BYTES) as u64;
        let full = self
            .written
            .last()
            .is_none_or(|&(_, episodes, bytes)| episodes > 0 && bytes + size > self.limit);
        if full {
            self.close()?;
            let path = self
                .dir
                .join(format!("shard-{:05}.tmp", self.written.len()));
            let file = std::fs::File::create(&path).map_err(|e| RldsError::io(&path, &e))?;
            self.file = Some(std::io::BufWriter::new(file));
            self.written.push((path, 0, 0));
        }
        let (path, episodes, bytes) = self.written.last_mut().expect("a shard is open");
        let file = self.file.as_mut().expect("a shard is open");
        write_record(file, record).map_err(|e| RldsError::io(path, &e))?;
        *episodes += 1;
        *bytes += size;
        Ok(())
    }

    fn close(&mut self) -> Result<(), RldsError> {
        if let (Some(mut file), Some((path, _, _))) = (self.file.take(), self.written.last()) {
            file.flush().map_err(|e| RldsError::io(path, &e))?;
        }
        Ok(())
    }

    /// Renames the shards to `<name>-train.tfrecord-XXXXX-of-NNNNN`.
    fn finish(mut self, name: &str) -> Result<Vec<(String, usize)>, RldsError> {
        self.close()?;
        let total = self.written.len();
        let mut shards = Vec::with_capacity(total);
        for (index, (path, episodes, _)) in self.written.iter().enumerate() {
            let file_name = shard_file_name(name, index, total);
            let target = self.dir.join(&file_name);
            std::fs::rename(path, &target).map_err(|e| RldsError::io(&target, &e))?;
            shards.push((file_name, *episodes));
        }
        Ok(shards)
    }
}

/// `dataset_info.json` (the `DatasetInfo` proto in JSON, as TFDS's `write_to_directory` writes
/// it): the name, version, file format, and the train split's shard lengths and bytes.
fn dataset_info(options: &RldsOptions, shards: &[(String, usize)], num_bytes: u64) -> Value {
    json!({
        "description": "Teleoperation episodes in RLDS, written by gra-repro's data.rlds_export.",
        "disableShuffling": true,
        "fileFormat": "tfrecord",
        "moduleName": "gra_repro.data_rlds_export",
        "name": options.name,
        "releaseNotes": {options.version.clone(): "Written by gra-repro's data.rlds_export."},
        "splits": [{
            "filepathTemplate": "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}",
            "name": SPLIT,
            "numBytes": num_bytes.to_string(),
            "shardLengths": shards.iter().map(|(_, n)| n.to_string()).collect::<Vec<_>>(),
        }],
        "version": options.version,
    })
}

fn write_json(path: &Path, value: &Value, indent: &[u8]) -> Result<(), RldsError> {
    let mut text = Vec::new();
    let formatter = serde_json::ser::PrettyFormatter::with_indent(indent);
    let mut serializer = serde_json::Serializer::with_formatter(&mut text, formatter);
    serde::Serialize::serialize(value, &mut serializer).expect("JSON values serialize");
    std::fs::write(path, text).map_err(|e| RldsError::io(path, &e))
}

/// Writes `episodes` as the TFDS dataset `options.name` into `dir/<name>/<version>/` (created;
/// it should not exist), with the waypoints projected through `waypoint_camera`.
pub fn write_rlds_dataset(
    dir: &Path,
    episodes: &[Episode],
    waypoint_camera: &Camera,
    options: &RldsOptions,
) -> Result<RldsSummary, RldsError> {
    check_options(dir, options)?;
    let shape = check_shape(dir, episodes, options)?;
    let out = version_dir(dir, options);
    std::fs::create_dir_all(&out).map_err(|e| RldsError::io(&out, &e))?;
    let mut shards = Shards {
        dir: out.clone(),
        limit: options.shard_mb as u64 * 1024 * 1024,
        written: Vec::new(),
        file: None,
    };
    let (mut num_bytes, mut steps) = (0u64, 0usize);
    for episode in episodes {
        let features = episode_features(episode, waypoint_camera, &shape).map_err(|e| {
            RldsError::new(
                dir,
                format!("episode `{}`: {e}", episode.meta.episode_id),
                "check the episode's frames and the camera",
            )
        })?;
        let record = encode_example(&features);
        num_bytes += record.len() as u64;
        steps += episode.steps.len();
        shards.add(&record)?;
    }
    let shards = shards.finish(&options.name)?;
    write_json(
        &out.join(FEATURES_FILE),
        &features_json(&feature_specs(&shape)),
        b"    ",
    )?;
    write_json(
        &out.join(DATASET_INFO_FILE),
        &dataset_info(options, &shards, num_bytes),
        b"  ",
    )?;
    Ok(RldsSummary {
        episodes: episodes.len(),
        steps,
        shards,
        num_bytes,
    })
}
