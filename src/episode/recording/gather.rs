//! The first pass over a recording (one MCAP file, or the split files of a rosbag2 folder in
//! order): every message of a mapped topic decoded into its stream, the TF transforms, the
//! attachments and the `episode` metadata. Frames are located, not held: an image sample is
//! its message's ordinal on the image topic, and [`super::frame_pass`] reads the frames the
//! control clock needs in a second pass, so the memory of a read does not grow with the bag. Nothing is fatal here except a file that is not
//! MCAP: a mistyped topic, an undecodable message or a NaN becomes a problem (the first per
//! topic and kind), and the pass goes on, so one read finds every problem.

use super::calibration_file::{CalibrationFile, isometry};
use super::layout::*;
use super::mapping::{EpisodeMapping, Role};
use super::mcap_scan::{ChunkView, McapSource, scan_source};
use super::ros2_messages::*;
use crate::episode::error::{EpisodeError, LogPlace};
use mcap::records::Record;
use nalgebra::Isometry3;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// One message of a stream: its log time, header stamp and decoded value.
pub struct Sample<T> {
    pub log_time_ns: u64,
    pub stamp_ns: Option<u64>,
    pub value: T,
}

/// One file of a recording: read from disk, or bytes already in memory.
pub struct Part<'a> {
    pub file: PathBuf,
    pub bytes: Option<&'a [u8]>,
}

impl Part<'_> {
    pub fn on_disk(file: PathBuf) -> Self {
        Part { file, bytes: None }
    }

    pub fn source(&self) -> McapSource<'_> {
        match self.bytes {
            Some(bytes) => McapSource::Bytes(bytes),
            None => McapSource::File(&self.file),
        }
    }
}

/// A camera frame as recorded: encoded (PNG/JPEG) or raw pixels.
pub enum Frame {
    Encoded(Vec<u8>),
    Raw {
        width: u32,
        height: u32,
        encoding: String,
        step: u32,
        data: Vec<u8>,
    },
}

/// Joint names and positions of one `JointState`.
pub struct Joints {
    pub names: Vec<String>,
    pub positions: Vec<f64>,
}

/// Everything gathered in the pass.
#[derive(Default)]
pub struct Recording {
    /// Topic → schema name of its first channel (every topic of the files).
    pub topic_types: BTreeMap<String, String>,
    pub counts: BTreeMap<String, usize>,
    /// Image samples; the value is the message's ordinal among the image topic's messages
    /// in file order (every message counted, across the recording's files).
    pub images: Vec<Sample<usize>>,
    image_messages: usize,
    pub image_frame_id: Option<String>,
    pub camera_info: Option<CameraInfo>,
    /// Transforms per TF topic, in the mapping's order of TF topics.
    pub transforms: Vec<Vec<TransformStamped>>,
    pub joints: Vec<Sample<Joints>>,
    pub poses: Vec<Sample<Isometry3<f64>>>,
    pub gripper: Vec<Sample<f64>>,
    pub actions: Vec<Sample<[f64; 7]>>,
    pub instruction: Option<String>,
    /// The `robot.urdf` attachment, else the first `/robot_description` message (what
    /// `robot_state_publisher` publishes, latched, and `ros2 bag record -a` keeps).
    pub urdf: Option<String>,
    robot_description: Option<String>,
    pub calibration: Option<CalibrationFile>,
    pub metadata: Option<BTreeMap<String, String>>,
    pub problems: Vec<EpisodeError>,
    /// (topic, kind) already reported, so a bad stream is one problem, not one per message.
    reported: BTreeSet<(String, &'static str)>,
    /// Mapped topics whose type is wrong: their messages are skipped.
    refused: BTreeSet<String>,
}

pub fn place(topic: &str, log_time_ns: u64) -> LogPlace {
    LogPlace {
        topic: Some(topic.to_string()),
        log_time_ns: Some(log_time_ns),
    }
}

impl Recording {
    /// Records `problem` unless one of `kind` was already recorded for `topic`.
    pub fn problem(&mut self, topic: &str, kind: &'static str, problem: EpisodeError) {
        if self.reported.insert((topic.to_string(), kind)) {
            self.problems.push(problem);
        }
    }

    /// The present topics, sorted.
    pub fn topics(&self) -> Vec<String> {
        self.topic_types.keys().cloned().collect()
    }

    /// Present topics whose type fits `role` (candidates for "map it with …").
    pub fn candidates(&self, role: Role) -> Vec<String> {
        self.topic_types
            .iter()
            .filter(|(_, ty)| role.types().iter().any(|t| t.schema_name() == ty.as_str()))
            .map(|(topic, _)| topic.clone())
            .collect()
    }
}

/// The roles each mapped topic plays (a topic may play two, e.g. joints and fingers).
fn roles_by_topic(mapping: &EpisodeMapping) -> BTreeMap<String, Vec<Role>> {
    let mut roles: BTreeMap<String, Vec<Role>> = BTreeMap::new();
    for (role, topic) in mapping.mapped_roles() {
        roles.entry(topic.to_string()).or_default().push(role);
    }
    roles
}

/// Every topic of the recording's channels with the schema name of its first channel (a pass
/// that decodes no message: what a mapping's fallbacks are resolved against and a mapping
/// template is filled from).
pub fn topic_types(parts: &[Part<'_>]) -> Result<BTreeMap<String, String>, EpisodeError> {
    let mut topics = BTreeMap::new();
    for part in parts {
        // A file's summary lists its channels: read from the end, not the whole file.
        if part.bytes.is_none()
            && let Some(found) = super::mcap_scan::summary_topics(&part.file)
        {
            for (topic, schema) in found {
                topics.entry(topic).or_insert(schema);
            }
            continue;
        }
        for (topic, schema) in super::mcap_scan::scanned_topics(part.source(), &part.file)? {
            topics.entry(topic).or_insert(schema);
        }
    }
    Ok(topics)
}

/// Reads every file of the recording in order; `label` names the recording in problems.
pub fn gather_recording(
    parts: &[Part<'_>],
    label: &Path,
    mapping: &EpisodeMapping,
) -> Result<Recording, EpisodeError> {
    let roles = roles_by_topic(mapping);
    let mut g = Recording {
        transforms: vec![Vec::new(); mapping.topics.tf.len()],
        ..Default::default()
    };
    for part in parts {
        let file = &part.file;
        // Schema and channel ids are per file.
        let mut schemas: BTreeMap<u16, (String, String)> = BTreeMap::new();
        let mut channels: BTreeMap<u16, String> = BTreeMap::new();
        let mut visit = |record: &Record<'_>| -> Result<(), EpisodeError> {
            match record {
                Record::Schema { header, .. } => {
                    schemas.insert(header.id, (header.name.clone(), header.encoding.clone()));
                }
                Record::Channel(channel) => {
                    let (name, encoding) =
                        schemas.get(&channel.schema_id).cloned().unwrap_or_default();
                    g.topic_types
                        .entry(channel.topic.clone())
                        .or_insert_with(|| name.clone());
                    check_channel(&mut g, &roles, mapping, channel, &name, &encoding, label);
                    channels.insert(channel.id, channel.topic.clone());
                }
                Record::Message { header, data } => {
                    let Some(topic) = channels.get(&header.channel_id) else {
                        return Err(EpisodeError::Malformed {
                            file: file.clone(),
                            detail: format!(
                                "message at log time {} ns on unknown channel {}",
                                header.log_time, header.channel_id
                            ),
                            after: LogPlace::default(),
                        });
                    };
                    *g.counts.entry(topic.clone()).or_insert(0) += 1;
                    if *topic == mapping.topics.image {
                        g.image_messages += 1;
                    }
                    if !g.refused.contains(topic) {
                        store_message(&mut g, &roles, mapping, topic, header.log_time, data, label);
                    }
                }
                Record::Attachment { header, data, .. } => {
                    store_attachment(&mut g, &header.name, data, label);
                }
                Record::Metadata(m) if m.name == METADATA_NAME => {
                    g.metadata = Some(m.metadata.clone());
                }
                _ => {}
            }
            Ok(())
        };
        scan_source(part.source(), file, ChunkView::RecordsOnly, &mut visit)?;
    }
    if g.urdf.is_none() {
        g.urdf = g.robot_description.take();
    }
    Ok(g)
}

/// Refuses a mapped topic whose channel has a type its role does not accept.
fn check_channel(
    g: &mut Recording,
    roles: &BTreeMap<String, Vec<Role>>,
    mapping: &EpisodeMapping,
    channel: &mcap::records::Channel,
    schema: &str,
    encoding: &str,
    label: &Path,
) {
    let topic = channel.topic.as_str();
    let accepted: Vec<Ros2Type> = match roles.get(topic) {
        Some(roles) => roles
            .iter()
            .flat_map(|r| r.types().iter().copied())
            .collect(),
        None if mapping.topics.tf.iter().any(|t| t == topic) => vec![Ros2Type::TfMessage],
        None => return,
    };
    let fits = accepted.iter().any(|t| t.schema_name() == schema)
        && encoding == SCHEMA_ENCODING
        && channel.message_encoding == MESSAGE_ENCODING;
    if !fits {
        g.refused.insert(topic.to_string());
        let expected = accepted
            .iter()
            .map(|t| t.schema_name())
            .collect::<Vec<_>>()
            .join(" or ");
        g.problem(
            topic,
            "schema",
            EpisodeError::WrongSchema {
                file: label.to_path_buf(),
                topic: topic.to_string(),
                expected: format!("{expected} ({SCHEMA_ENCODING}/{MESSAGE_ENCODING})"),
                found: format!("{schema} ({encoding}/{})", channel.message_encoding),
            },
        );
    }
}

/// Decodes one message of a mapped topic into its streams (other topics are only counted).
#[allow(clippy::too_many_arguments)]
fn store_message(
    g: &mut Recording,
    roles: &BTreeMap<String, Vec<Role>>,
    mapping: &EpisodeMapping,
    topic: &str,
    t: u64,
    data: &[u8],
    label: &Path,
) {
    if let Some(index) = mapping.topics.tf.iter().position(|tf| tf == topic) {
        match decode_tf(data) {
            Ok(transforms) => g.transforms[index].extend(transforms),
            Err(e) => g.problem(topic, "decode", bad_message(label, topic, t, e.to_string())),
        }
    }
    if topic == TOPIC_ROBOT_DESCRIPTION && g.robot_description.is_none() {
        // Undecodable: as an unreadable attachment, a problem only where a URDF is needed.
        g.robot_description = decode_string(data).ok();
    }
    let Some(topic_roles) = roles.get(topic) else {
        return;
    };
    let schema = g.topic_types.get(topic).cloned().unwrap_or_default();
    for &role in topic_roles {
        if let Err(problem) = store_role(g, role, mapping, &schema, topic, t, data, label) {
            let kind = match &problem {
                EpisodeError::NonFinite { .. } => "non_finite",
                _ => "decode",
            };
            g.problem(topic, kind, problem);
        }
    }
}

fn bad_message(label: &Path, topic: &str, t: u64, detail: String) -> EpisodeError {
    EpisodeError::BadMessage {
        file: label.to_path_buf(),
        place: place(topic, t),
        detail,
    }
}

#[allow(clippy::too_many_arguments)]
fn store_role(
    g: &mut Recording,
    role: Role,
    mapping: &EpisodeMapping,
    schema: &str,
    topic: &str,
    t: u64,
    data: &[u8],
    label: &Path,
) -> Result<(), EpisodeError> {
    let bad = |detail: String| bad_message(label, topic, t, detail);
    let non_finite = |field| EpisodeError::NonFinite {
        file: label.to_path_buf(),
        place: place(topic, t),
        field,
    };
    match role {
        Role::Image if schema == Ros2Type::Image.schema_name() => {
            let m = Image::decode(data).map_err(|e| bad(e.to_string()))?;
            if !super::frame_codec::RAW_ENCODINGS.contains(&m.encoding.as_str()) {
                return Err(bad(format!(
                    "raw image encoding `{}` is not read (only rgb8, bgr8, mono8)\n\nhint: \
                     record the colour stream as rgb8 (realsense2_camera's default), or its \
                     `/compressed` topic as PNG or JPEG",
                    m.encoding
                )));
            }
            g.image_frame_id
                .get_or_insert_with(|| m.header.frame_id.clone());
            g.images.push(Sample {
                log_time_ns: t,
                stamp_ns: Some(m.header.stamp_ns),
                value: g.image_messages - 1,
            });
        }
        Role::Image => {
            let m = CompressedImage::decode(data).map_err(|e| bad(e.to_string()))?;
            g.image_frame_id
                .get_or_insert_with(|| m.header.frame_id.clone());
            g.images.push(Sample {
                log_time_ns: t,
                stamp_ns: Some(m.header.stamp_ns),
                value: g.image_messages - 1,
            });
        }
        Role::CameraInfo => {
            if g.camera_info.is_none() {
                g.camera_info = Some(CameraInfo::decode(data).map_err(|e| bad(e.to_string()))?);
            }
        }
        Role::JointStates => {
            let m = JointState::decode(data).map_err(|e| bad(e.to_string()))?;
            g.joints.push(Sample {
                log_time_ns: t,
                stamp_ns: Some(m.header.stamp_ns),
                value: Joints {
                    names: m.name,
                    positions: m.position,
                },
            });
        }
        Role::EePose => {
            let m = PoseStamped::decode(data).map_err(|e| bad(e.to_string()))?;
            let pose = isometry(m.position_m, m.orientation_xyzw)
                .ok_or_else(|| non_finite("ee_pose.pose"))?;
            g.poses.push(Sample {
                log_time_ns: t,
                stamp_ns: Some(m.header.stamp_ns),
                value: pose,
            });
        }
        Role::Gripper => {
            let (width, stamp_ns) = if schema == Ros2Type::JointState.schema_name() {
                let m = JointState::decode(data).map_err(|e| bad(e.to_string()))?;
                (
                    finger_width(&m, &mapping.joints.fingers).map_err(bad)?,
                    Some(m.header.stamp_ns),
                )
            } else {
                (decode_float64(data).map_err(|e| bad(e.to_string()))?, None)
            };
            if !width.is_finite() {
                return Err(non_finite("gripper width"));
            }
            g.gripper.push(Sample {
                log_time_ns: t,
                stamp_ns,
                value: width,
            });
        }
        Role::Action => {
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
        }
        Role::Instruction => {
            if g.instruction.is_none() {
                g.instruction = Some(decode_string(data).map_err(|e| bad(e.to_string()))?);
            }
        }
    }
    Ok(())
}

/// The gripper width of a finger `JointState`: the sum of the named finger joints (all of the
/// message's joints when none are named).
fn finger_width(m: &JointState, fingers: &[String]) -> Result<f64, String> {
    if fingers.is_empty() {
        return Ok(m.position.iter().sum());
    }
    fingers
        .iter()
        .map(|name| {
            m.name
                .iter()
                .position(|n| n == name)
                .and_then(|i| m.position.get(i).copied())
                .ok_or_else(|| {
                    format!(
                        "finger joint `{name}` is not in the message (joints: {})\n\nhint: set \
                         `[joints] fingers` in the mapping to the recorded names",
                        m.name.join(", ")
                    )
                })
        })
        .sum()
}

/// Keeps the URDF and calibration attachments (others are ignored); an unreadable one is a
/// problem only where it is used, so it is kept as absent here.
fn store_attachment(g: &mut Recording, name: &str, data: &[u8], label: &Path) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if name == URDF_ATTACHMENT {
        g.urdf = Some(text.to_string());
    } else if name == CALIBRATION_ATTACHMENT {
        match CalibrationFile::from_toml(text) {
            Ok(parsed) => g.calibration = Some(parsed),
            Err(e) => g.problem(
                CALIBRATION_ATTACHMENT,
                "attachment",
                EpisodeError::BadMetadata {
                    file: label.to_path_buf(),
                    detail: format!("attachment `{CALIBRATION_ATTACHMENT}`: {e}"),
                },
            ),
        }
    }
}
