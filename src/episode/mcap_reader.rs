//! Reads an episode MCAP file (layout in docs/formats.md) into an [`Episode`] on the control
//! clock. It accepts what real recorders produce: chunked or not, any compression, with or
//! without summary, messages out of log-time order (each stream is sorted by log time), extra
//! topics (ignored, listed in the report) and several cameras (one chosen by name). The control
//! clock starts at the first commanded action and ticks at `control_hz` until the last one;
//! every stream is resampled onto it by [`ResampleRule`], and ticks without a sample within the
//! maximum skew are gaps, reported and then either fatal or dropped ([`GapPolicy`]).

use super::calibration_file::{CalibrationFile, isometry};
use super::error::{EpisodeError, LogPlace};
use super::frame_codec::decode_frame;
use super::layout::*;
use super::mcap_scan::{ChunkView, scan_records};
use super::resample::{GapRun, Interpolation, Pick, ResampleRule, gap_runs, pick};
use super::ros2_messages::*;
use super::{Episode, EpisodeMeta, EpisodeStep};
use crate::camera::Camera;
use crate::image::RgbImage;
use mcap::records::Record;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// What to do with control ticks where a stream has a gap.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum GapPolicy {
    /// The first gap is an error (`EpisodeError::Gap`).
    Fail,
    /// Ticks with a gap on any stream are left out of the episode (listed in the report).
    DropSteps,
}

/// How to read an episode.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ReadOptions {
    /// The camera to read (its topics are `/camera/<name>/…`). Default `third_person`.
    pub camera: String,
    /// Control rate, Hz. Default 10.
    pub control_hz: f64,
    pub resample: ResampleRule,
    /// Default `fail`.
    pub on_gap: GapPolicy,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            camera: DEFAULT_CAMERA.into(),
            control_hz: 10.0,
            resample: ResampleRule::default(),
            on_gap: GapPolicy::Fail,
        }
    }
}

/// What the reader found and did, beside the episode.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ReadReport {
    /// Messages per layout topic that was read.
    pub messages: BTreeMap<String, usize>,
    /// Topics present but not used (other cameras, extra sensors).
    pub ignored_topics: Vec<String>,
    /// Largest |tick − nearest sample| per resampled topic, ns.
    pub max_skew_ns: BTreeMap<String, u64>,
    /// Gap runs (tick indices on the full control clock).
    pub gaps: Vec<GapRun>,
    /// Ticks left out under `GapPolicy::DropSteps`.
    pub dropped_steps: Vec<usize>,
    /// Ticks on the full control clock.
    pub ticks: usize,
}

/// One message of a stream: its log time and decoded value.
struct Sample<T> {
    log_time_ns: u64,
    stamp_ns: Option<u64>,
    value: T,
}

/// Everything gathered in the pass over the file.
#[derive(Default)]
struct Gathered {
    schemas: BTreeMap<u16, (String, String)>,
    channels: BTreeMap<u16, String>,
    counts: BTreeMap<String, usize>,
    images: Vec<Sample<Vec<u8>>>,
    camera_info: Option<CameraInfo>,
    transforms: Vec<TransformStamped>,
    joints: Vec<Sample<Vec<f64>>>,
    /// The names of each joint message, parallel to `joints` until `select_arm_joints`.
    joint_names: Vec<Vec<String>>,
    poses: Vec<Sample<Isometry3<f64>>>,
    gripper: Vec<Sample<f64>>,
    actions: Vec<Sample<[f64; 7]>>,
    instruction: Option<String>,
    urdf: Option<String>,
    calibration: Option<CalibrationFile>,
    metadata: Option<BTreeMap<String, String>>,
}

fn place(topic: &str, log_time_ns: u64) -> LogPlace {
    LogPlace {
        topic: Some(topic.to_string()),
        log_time_ns: Some(log_time_ns),
    }
}

/// Reads `path` (one read into memory).
pub fn read_episode(
    path: &Path,
    options: &ReadOptions,
) -> Result<(Episode, ReadReport), EpisodeError> {
    let bytes = std::fs::read(path).map_err(|source| EpisodeError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    read_episode_bytes(&bytes, path, options)
}

/// Reads an episode from bytes; `file` names it in errors.
pub fn read_episode_bytes(
    bytes: &[u8],
    file: &Path,
    options: &ReadOptions,
) -> Result<(Episode, ReadReport), EpisodeError> {
    if !(options.control_hz.is_finite() && options.control_hz > 0.0) {
        return Err(EpisodeError::BadParameter {
            name: "control_hz",
            detail: format!("must be a positive rate in Hz, got {}", options.control_hz),
        });
    }
    let gathered = gather(bytes, file, &options.camera)?;
    assemble(gathered, file, options)
}

/// The topics of the chosen camera.
struct CameraTopics {
    image: String,
    info: String,
}

fn gather(bytes: &[u8], file: &Path, camera: &str) -> Result<Gathered, EpisodeError> {
    let topics = CameraTopics {
        image: image_topic(camera),
        info: camera_info_topic(camera),
    };
    let expected: BTreeMap<String, Ros2Type> = required_topics(camera).into_iter().collect();
    let mut g = Gathered::default();
    // The channel table lives beside `g` while scanning: a message borrows its topic from it
    // while being stored into `g`.
    let mut channels: BTreeMap<u16, String> = BTreeMap::new();
    let mut visit = |record: &Record<'_>| -> Result<(), EpisodeError> {
        match record {
            Record::Schema { header, .. } => {
                g.schemas
                    .insert(header.id, (header.name.clone(), header.encoding.clone()));
            }
            Record::Channel(channel) => {
                check_channel_schema(channel, &expected, &g.schemas, file)?;
                channels.insert(channel.id, channel.topic.clone());
            }
            Record::Message { header, data } => {
                let Some(topic) = channels.get(&header.channel_id) else {
                    return Err(EpisodeError::Malformed {
                        file: file.to_path_buf(),
                        detail: format!(
                            "message at log time {} ns on unknown channel {}",
                            header.log_time, header.channel_id
                        ),
                        after: LogPlace::default(),
                    });
                };
                *g.counts.entry(topic.clone()).or_insert(0) += 1;
                store_message(&mut g, &topics, topic, header.log_time, data, file)?;
            }
            Record::Attachment { header, data, .. } => {
                store_attachment(&mut g, &header.name, data, file)?;
            }
            Record::Metadata(m) if m.name == METADATA_NAME => {
                g.metadata = Some(m.metadata.clone());
            }
            _ => {}
        }
        Ok(())
    };
    scan_records(bytes, file, ChunkView::RecordsOnly, &mut visit)?;
    g.channels = channels;
    Ok(g)
}

/// Refuses a layout topic whose channel has another schema or encoding than the layout's.
fn check_channel_schema(
    channel: &mcap::records::Channel,
    expected: &BTreeMap<String, Ros2Type>,
    schemas: &BTreeMap<u16, (String, String)>,
    file: &Path,
) -> Result<(), EpisodeError> {
    let Some(ty) = expected.get(&channel.topic) else {
        return Ok(());
    };
    let (name, encoding) = schemas.get(&channel.schema_id).cloned().unwrap_or_default();
    if name != ty.schema_name()
        || encoding != SCHEMA_ENCODING
        || channel.message_encoding != MESSAGE_ENCODING
    {
        return Err(EpisodeError::WrongSchema {
            file: file.to_path_buf(),
            topic: channel.topic.clone(),
            expected: format!(
                "{} ({SCHEMA_ENCODING}/{MESSAGE_ENCODING})",
                ty.schema_name()
            ),
            found: format!("{name} ({encoding}/{})", channel.message_encoding),
        });
    }
    Ok(())
}

/// Decodes one message of a layout topic into its stream (other topics are only counted).
fn store_message(
    g: &mut Gathered,
    topics: &CameraTopics,
    topic: &str,
    t: u64,
    data: &[u8],
    file: &Path,
) -> Result<(), EpisodeError> {
    let bad = |detail: String| EpisodeError::BadMessage {
        file: file.to_path_buf(),
        place: place(topic, t),
        detail,
    };
    let non_finite = |field| EpisodeError::NonFinite {
        file: file.to_path_buf(),
        place: place(topic, t),
        field,
    };
    if topic == topics.image {
        let m = CompressedImage::decode(data).map_err(|e| bad(e.to_string()))?;
        g.images.push(Sample {
            log_time_ns: t,
            stamp_ns: Some(m.header.stamp_ns),
            value: m.data.to_vec(),
        });
    } else if topic == topics.info {
        if g.camera_info.is_none() {
            g.camera_info = Some(CameraInfo::decode(data).map_err(|e| bad(e.to_string()))?);
        }
    } else if topic == TOPIC_TF_STATIC {
        g.transforms
            .extend(decode_tf(data).map_err(|e| bad(e.to_string()))?);
    } else if topic == TOPIC_JOINT_STATES {
        let m = JointState::decode(data).map_err(|e| bad(e.to_string()))?;
        if m.position.iter().any(|v| !v.is_finite()) {
            return Err(non_finite("joint_states.position"));
        }
        g.joints.push(Sample {
            log_time_ns: t,
            stamp_ns: Some(m.header.stamp_ns),
            value: m.position,
        });
        g.joint_names.push(m.name);
    } else if topic == TOPIC_EE_POSE {
        let m = PoseStamped::decode(data).map_err(|e| bad(e.to_string()))?;
        let pose =
            isometry(m.position_m, m.orientation_xyzw).ok_or_else(|| non_finite("ee_pose.pose"))?;
        g.poses.push(Sample {
            log_time_ns: t,
            stamp_ns: Some(m.header.stamp_ns),
            value: pose,
        });
    } else if topic == TOPIC_GRIPPER_WIDTH {
        let width = decode_float64(data).map_err(|e| bad(e.to_string()))?;
        if !width.is_finite() {
            return Err(non_finite("gripper_width.data"));
        }
        g.gripper.push(Sample {
            log_time_ns: t,
            stamp_ns: None,
            value: width,
        });
    } else if topic == TOPIC_ACTION {
        let values = decode_float64_array(data).map_err(|e| bad(e.to_string()))?;
        let action: [f64; 7] = values
            .as_slice()
            .try_into()
            .map_err(|_| bad(format!("action has {} values, expected 7", values.len())))?;
        if action.iter().any(|v| !v.is_finite()) {
            return Err(non_finite("action.data"));
        }
        g.actions.push(Sample {
            log_time_ns: t,
            stamp_ns: None,
            value: action,
        });
    } else if topic == TOPIC_INSTRUCTION && g.instruction.is_none() {
        g.instruction = Some(decode_string(data).map_err(|e| bad(e.to_string()))?);
    }
    Ok(())
}

/// Keeps the URDF and calibration attachments (others are ignored).
fn store_attachment(
    g: &mut Gathered,
    name: &str,
    data: &[u8],
    file: &Path,
) -> Result<(), EpisodeError> {
    let text = || {
        String::from_utf8(data.to_vec()).map_err(|_| EpisodeError::BadMetadata {
            file: file.to_path_buf(),
            detail: format!("attachment `{name}` is not UTF-8"),
        })
    };
    if name == URDF_ATTACHMENT {
        g.urdf = Some(text()?);
    } else if name == CALIBRATION_ATTACHMENT {
        let parsed =
            CalibrationFile::from_toml(&text()?).map_err(|e| EpisodeError::BadMetadata {
                file: file.to_path_buf(),
                detail: format!("attachment `{CALIBRATION_ATTACHMENT}`: {e}"),
            })?;
        g.calibration = Some(parsed);
    }
    Ok(())
}

/// Sorts a stream by log time and checks that its sensor clock advances with it.
fn sort_and_check<T>(
    samples: &mut [Sample<T>],
    file: &Path,
    topic: &str,
) -> Result<(), EpisodeError> {
    samples.sort_by_key(|s| s.log_time_ns);
    for pair in samples.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        let stamps_stall = matches!((a.stamp_ns, b.stamp_ns), (Some(x), Some(y)) if y <= x);
        if stamps_stall || a.log_time_ns == b.log_time_ns {
            return Err(EpisodeError::NonMonotonicClock {
                file: file.to_path_buf(),
                place: place(topic, b.log_time_ns),
                previous_stamp_ns: a.stamp_ns.unwrap_or(a.log_time_ns),
                stamp_ns: b.stamp_ns.unwrap_or(b.log_time_ns),
            });
        }
    }
    Ok(())
}

fn missing(file: &Path, topic: &str, g: &Gathered) -> EpisodeError {
    EpisodeError::MissingTopic {
        file: file.to_path_buf(),
        topic: topic.to_string(),
        available: g
            .channels
            .values()
            .cloned()
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect(),
    }
}

#[allow(non_snake_case)]
fn camera_from(g: &Gathered, file: &Path, camera: &str) -> Result<Camera, EpisodeError> {
    let info = g
        .camera_info
        .as_ref()
        .ok_or_else(|| missing(file, &camera_info_topic(camera), g))?;
    let frame = camera_frame(camera);
    let root = g.urdf.as_deref().and_then(urdf_root_link);
    let is_base = |f: &str| f == BASE_FRAME || root.as_deref() == Some(f);
    let from_tf = g
        .transforms
        .iter()
        .find(|t| t.child_frame_id == frame && is_base(&t.header.frame_id))
        .and_then(|t| isometry(t.translation_m, t.rotation_xyzw));
    let from_file = g
        .calibration
        .as_ref()
        .and_then(|c| c.camera.iter().find(|c| c.name == camera))
        .and_then(|c| c.to_camera())
        .map(|c| c.base_T_camera);
    let base_T_camera = from_tf
        .or(from_file)
        .ok_or_else(|| EpisodeError::BadMetadata {
            file: file.to_path_buf(),
            detail: format!(
                "no extrinsics for camera `{camera}`: neither a `{TOPIC_TF_STATIC}` transform \
             {BASE_FRAME} → {frame} nor a `{CALIBRATION_ATTACHMENT}` entry"
            ),
        })?;
    let mut distortion = [0.0; 5];
    for (d, v) in distortion.iter_mut().zip(&info.d) {
        *d = *v;
    }
    let (fx, cx, fy, cy) = (info.k[0], info.k[2], info.k[4], info.k[5]);
    if [fx, fy, cx, cy]
        .iter()
        .chain(&distortion)
        .any(|v| !v.is_finite())
        || fx <= 0.0
        || fy <= 0.0
    {
        return Err(EpisodeError::BadMetadata {
            file: file.to_path_buf(),
            detail: format!(
                "`{}`: intrinsics not finite and positive",
                camera_info_topic(camera)
            ),
        });
    }
    Ok(Camera {
        width: info.width,
        height: info.height,
        fx,
        fy,
        cx,
        cy,
        distortion,
        base_T_camera,
    })
}

/// Interim (until the reader takes a frame mapping): the URDF's root link, accepted as the base
/// frame beside [`BASE_FRAME`].
fn urdf_root_link(urdf: &str) -> Option<String> {
    let robot = crate::robot::Robot::from_urdf_str(urdf).ok()?;
    Some(robot.links[robot.root_link].name.clone())
}

/// Interim (until the reader takes a joint mapping): keeps of each joint message the arm
/// chain's joints (the URDF's chain to its default tip link) by name, else its first N values;
/// without a usable URDF every value.
fn select_arm_joints(g: &mut Gathered) {
    let Some(arm) = g.urdf.as_deref().and_then(|urdf| {
        let robot = crate::robot::Robot::from_urdf_str(urdf).ok()?;
        Some(robot.chain(robot.default_tip_link()).ok()?.variable_names)
    }) else {
        return;
    };
    for (sample, names) in g.joints.iter_mut().zip(&g.joint_names) {
        let by_name: Option<Vec<f64>> = arm
            .iter()
            .map(|a| {
                let i = names.iter().position(|n| n == a)?;
                sample.value.get(i).copied()
            })
            .collect();
        match by_name {
            Some(values) => sample.value = values,
            None => sample.value.truncate(arm.len()),
        }
    }
}

fn meta_from(g: &Gathered, file: &Path) -> Result<EpisodeMeta, EpisodeError> {
    let bad = |detail: String| EpisodeError::BadMetadata {
        file: file.to_path_buf(),
        detail,
    };
    let m = g.metadata.as_ref().ok_or_else(|| {
        bad(format!(
            "no `{METADATA_NAME}` metadata record (task, instruction, episode_id, success)"
        ))
    })?;
    let field = |key: &str| {
        m.get(key)
            .cloned()
            .ok_or_else(|| bad(format!("metadata `{METADATA_NAME}` lacks `{key}`")))
    };
    let success = match field("success")?.as_str() {
        "true" => true,
        "false" => false,
        other => {
            return Err(bad(format!(
                "metadata `success` is `{other}`, expected true or false"
            )));
        }
    };
    Ok(EpisodeMeta {
        task: field("task")?,
        instruction: match &g.instruction {
            Some(text) => text.clone(),
            None => field("instruction")?,
        },
        episode_id: field("episode_id")?,
        success,
    })
}

fn times<T>(samples: &[Sample<T>]) -> Vec<u64> {
    samples.iter().map(|s| s.log_time_ns).collect()
}

fn lerp(a: f64, b: f64, w: f64) -> f64 {
    a + (b - a) * w
}

/// Checks that every layout topic is present, reads the camera and metadata, and sorts each
/// stream (all joint messages must have one length).
fn check_streams(
    g: &mut Gathered,
    file: &Path,
    camera_name: &str,
) -> Result<(Camera, EpisodeMeta), EpisodeError> {
    let image = image_topic(camera_name);
    // Presence first, in layout order, so the error names the first missing topic.
    for (topic, _) in required_topics(camera_name) {
        if g.counts.get(&topic).copied().unwrap_or(0) == 0 {
            return Err(missing(file, &topic, g));
        }
    }
    let camera = camera_from(g, file, camera_name)?;
    let meta = meta_from(g, file)?;
    select_arm_joints(g);
    sort_and_check(&mut g.images, file, &image)?;
    sort_and_check(&mut g.joints, file, TOPIC_JOINT_STATES)?;
    sort_and_check(&mut g.poses, file, TOPIC_EE_POSE)?;
    sort_and_check(&mut g.gripper, file, TOPIC_GRIPPER_WIDTH)?;
    sort_and_check(&mut g.actions, file, TOPIC_ACTION)?;
    let joint_count = g.joints[0].value.len();
    if let Some(s) = g.joints.iter().find(|s| s.value.len() != joint_count) {
        return Err(EpisodeError::BadMessage {
            file: file.to_path_buf(),
            place: place(TOPIC_JOINT_STATES, s.log_time_ns),
            detail: format!(
                "{} joint positions, earlier messages had {joint_count}",
                s.value.len()
            ),
        });
    }
    Ok((camera, meta))
}

/// The control clock: t_k = t_0 + round(k · 1e9 / hz), from the first to the last command;
/// returns t_0 and the ticks.
fn control_clock(actions: &[Sample<[f64; 7]>], control_hz: f64) -> (u64, Vec<u64>) {
    let t0 = actions[0].log_time_ns;
    let t_end = actions[actions.len() - 1].log_time_ns;
    let period_ns = 1e9 / control_hz;
    let ticks = ((t_end - t0) as f64 / period_ns + 0.5).floor() as usize + 1;
    let grid = (0..ticks)
        .map(|k| t0 + (k as f64 * period_ns).round() as u64)
        .collect();
    (t0, grid)
}

/// Each stream's pick per control tick (`None`: a gap).
struct Picks {
    image: Vec<Option<Pick>>,
    joint: Vec<Option<Pick>>,
    pose: Vec<Option<Pick>>,
    gripper: Vec<Option<Pick>>,
    action: Vec<Option<Pick>>,
}

impl Picks {
    /// Whether every stream has a sample at tick `k`.
    fn complete(&self, k: usize) -> bool {
        self.image[k].is_some()
            && self.joint[k].is_some()
            && self.pose[k].is_some()
            && self.gripper[k].is_some()
            && self.action[k].is_some()
    }
}

/// Resamples every stream onto the clock, recording each one's largest skew and its gaps.
fn resample_streams(
    g: &Gathered,
    grid: &[u64],
    image: &str,
    rule: ResampleRule,
    report: &mut ReadReport,
) -> Picks {
    let ticks = grid.len();
    let mut resample = |topic: &str, stream_times: &[u64], interpolation: Interpolation| {
        let picks: Vec<Option<Pick>> = grid
            .iter()
            .map(|&t| pick(stream_times, t, interpolation, rule.max_skew_ns))
            .collect();
        let skew = grid
            .iter()
            .zip(&picks)
            .filter_map(|(&t, p)| p.map(|p| stream_times[p.nearest()].abs_diff(t)))
            .max()
            .unwrap_or(0);
        report.max_skew_ns.insert(topic.to_string(), skew);
        let holes: Vec<usize> = (0..ticks).filter(|&k| picks[k].is_none()).collect();
        report.gaps.extend(gap_runs(topic, &holes));
        picks
    };
    Picks {
        image: resample(image, &times(&g.images), Interpolation::Nearest),
        joint: resample(TOPIC_JOINT_STATES, &times(&g.joints), rule.interpolation),
        pose: resample(TOPIC_EE_POSE, &times(&g.poses), rule.interpolation),
        gripper: resample(TOPIC_GRIPPER_WIDTH, &times(&g.gripper), rule.interpolation),
        action: resample(TOPIC_ACTION, &times(&g.actions), Interpolation::Nearest),
    }
}

/// Decoded frames and how many kept ticks still use each.
struct FrameCache {
    frames: BTreeMap<usize, RgbImage>,
    uses: BTreeMap<usize, usize>,
}

impl FrameCache {
    /// Frame `frame_index` for one tick: the last use moves it out instead of copying it.
    fn take(&mut self, frame_index: usize) -> Option<RgbImage> {
        let remaining = self.uses.entry(frame_index).or_insert(1);
        *remaining -= 1;
        if *remaining == 0 {
            self.frames.remove(&frame_index)
        } else {
            self.frames.get(&frame_index).cloned()
        }
    }
}

/// The frames the kept ticks show, each decoded once (in parallel: the reader's dominant
/// cost) and checked against the camera's size.
fn decode_frames(
    g: &Gathered,
    kept: &[usize],
    image_picks: &[Option<Pick>],
    camera: &Camera,
    image: &str,
    file: &Path,
) -> Result<FrameCache, EpisodeError> {
    let needed: BTreeSet<usize> = kept
        .iter()
        .filter_map(|&k| image_picks[k].map(Pick::nearest))
        .collect();
    let needed: Vec<usize> = needed.into_iter().collect();
    let decoded: Vec<Result<RgbImage, EpisodeError>> = needed
        .par_iter()
        .map(|&i| {
            let frame =
                decode_frame(&g.images[i].value).map_err(|detail| EpisodeError::BadMessage {
                    file: file.to_path_buf(),
                    place: place(image, g.images[i].log_time_ns),
                    detail,
                })?;
            if (frame.width, frame.height) != (camera.width, camera.height) {
                return Err(EpisodeError::BadMessage {
                    file: file.to_path_buf(),
                    place: place(image, g.images[i].log_time_ns),
                    detail: format!(
                        "frame is {}×{}, camera_info says {}×{}",
                        frame.width, frame.height, camera.width, camera.height
                    ),
                });
            }
            Ok(frame)
        })
        .collect();
    let mut frames: BTreeMap<usize, RgbImage> = BTreeMap::new();
    for (i, frame) in needed.iter().zip(decoded) {
        frames.insert(*i, frame?);
    }
    // How many ticks use each frame.
    let mut uses: BTreeMap<usize, usize> = BTreeMap::new();
    for &k in kept {
        if let Some(p) = image_picks[k] {
            *uses.entry(p.nearest()).or_insert(0) += 1;
        }
    }
    Ok(FrameCache { frames, uses })
}

/// Joint positions at a pick: the sample, or the linear blend of two.
fn joints_at(joints: &[Sample<Vec<f64>>], pick: Pick) -> Vec<f64> {
    match pick {
        Pick::At(i) => joints[i].value.clone(),
        Pick::Between(i, w) => joints[i]
            .value
            .iter()
            .zip(&joints[i + 1].value)
            .map(|(&a, &b)| lerp(a, b, w))
            .collect(),
    }
}

/// End-effector pose at a pick: the sample, or lerped translation and slerped rotation.
fn pose_at(poses: &[Sample<Isometry3<f64>>], pick: Pick) -> Isometry3<f64> {
    match pick {
        Pick::At(i) => poses[i].value,
        Pick::Between(i, w) => {
            let (a, b) = (&poses[i].value, &poses[i + 1].value);
            let translation = a.translation.vector.lerp(&b.translation.vector, w);
            // Slerp along the shorter arc; antipodal pairs (no unique arc) keep the nearer.
            let rotation: UnitQuaternion<f64> = a
                .rotation
                .try_slerp(&b.rotation, w, 1e-9)
                .unwrap_or(if w > 0.5 { b.rotation } else { a.rotation });
            Isometry3::from_parts(Translation3::from(translation), rotation)
        }
    }
}

/// Gripper width at a pick: the sample, or the linear blend of two.
fn gripper_at(gripper: &[Sample<f64>], pick: Pick) -> f64 {
    match pick {
        Pick::At(i) => gripper[i].value,
        Pick::Between(i, w) => lerp(gripper[i].value, gripper[i + 1].value, w),
    }
}

/// The error for a gap run under `GapPolicy::Fail`, its times from the first tick.
fn gap_error(run: &GapRun, grid: &[u64], t0: u64, rule: ResampleRule, file: &Path) -> EpisodeError {
    EpisodeError::Gap {
        file: file.to_path_buf(),
        topic: run.topic.clone(),
        from_ns: grid[run.first_step] - t0,
        to_ns: grid[run.last_step] - t0,
        missing_steps: run.last_step - run.first_step + 1,
        max_skew_ns: rule.max_skew_ns,
    }
}

/// Message counts of the layout topics read, and the names of the other topics.
fn tally_topics(counts: &BTreeMap<String, usize>, camera_name: &str, report: &mut ReadReport) {
    for (topic, count) in counts {
        // Interim: the writer's viewer topics count as layout topics, not as foreign ones.
        let used = required_topics(camera_name).iter().any(|(t, _)| t == topic)
            || topic == TOPIC_TF
            || topic == TOPIC_ROBOT_DESCRIPTION;
        if used {
            report.messages.insert(topic.clone(), *count);
        } else {
            report.ignored_topics.push(topic.clone());
        }
    }
}

fn assemble(
    mut g: Gathered,
    file: &Path,
    options: &ReadOptions,
) -> Result<(Episode, ReadReport), EpisodeError> {
    let camera_name = options.camera.as_str();
    let image = image_topic(camera_name);
    let (camera, meta) = check_streams(&mut g, file, camera_name)?;
    let (t0, grid) = control_clock(&g.actions, options.control_hz);
    let ticks = grid.len();
    let rule = options.resample;
    let mut report = ReadReport {
        ticks,
        ..Default::default()
    };
    let picks = resample_streams(&g, &grid, &image, rule, &mut report);
    if let (GapPolicy::Fail, Some(run)) = (options.on_gap, report.gaps.first()) {
        return Err(gap_error(run, &grid, t0, rule, file));
    }
    let kept: Vec<usize> = (0..ticks).filter(|&k| picks.complete(k)).collect();
    let kept_set: BTreeSet<usize> = kept.iter().copied().collect();
    report.dropped_steps = (0..ticks).filter(|k| !kept_set.contains(k)).collect();
    let mut frames = decode_frames(&g, &kept, &picks.image, &camera, &image, file)?;

    let mut steps = Vec::with_capacity(kept.len());
    for &k in &kept {
        // Every pick below is Some: `kept` holds only ticks where all streams have one.
        let (Some(ip), Some(jp), Some(pp), Some(gp), Some(ap)) = (
            picks.image[k],
            picks.joint[k],
            picks.pose[k],
            picks.gripper[k],
            picks.action[k],
        ) else {
            continue;
        };
        let image = frames
            .take(ip.nearest())
            .ok_or_else(|| EpisodeError::BadMessage {
                file: file.to_path_buf(),
                place: place(&image, grid[k]),
                detail: "frame was not decoded".into(),
            })?;
        steps.push(EpisodeStep {
            time_ns: grid[k] - t0,
            image,
            joint_positions_rad: joints_at(&g.joints, jp),
            ee_pose: pose_at(&g.poses, pp),
            gripper_width_m: gripper_at(&g.gripper, gp),
            action: g.actions[ap.nearest()].value,
        });
    }

    tally_topics(&g.counts, camera_name, &mut report);
    let episode = Episode {
        meta,
        camera,
        urdf: g.urdf,
        control_hz: options.control_hz,
        steps,
    };
    Ok((episode, report))
}

#[cfg(test)]
mod tests;
