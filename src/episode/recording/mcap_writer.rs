//! Writes episodes as MCAP files in the layout of [`super::layout`]: ROS 2 messages (CDR) on the
//! layout's topics, the URDF and calibration TOML as attachments, [`EpisodeMeta`] as the
//! `episode` metadata record. With a URDF that describes the recorded arm, a whole episode also
//! carries what viewers need to draw the robot ([`super::robot_frames`]): `/robot_description`,
//! the URDF's joint names (fingers included) on `/robot/joint_states`, its root link as the base
//! frame, and the link transforms on `/tf` and `/tf_static`. [`EpisodeWriter`] writes message by message at any log time (real
//! recorders jitter and drop; tests use that); [`write_episode`] writes a whole [`Episode`] on
//! its control clock. Log times are `start_time_ns + time_ns`. The bytes are deterministic:
//! same episode and options, same file (single-threaded zstd, no wall clock).

use super::calibration_file::{CalibrationFile, CameraCalibration};
use super::layout::*;
use super::robot_frames::{LinkTransform, RobotFrames};
use super::ros2_messages::*;
use crate::camera::Camera;
use crate::episode::error::EpisodeError;
use crate::episode::{Episode, EpisodeMeta};
use crate::image::RgbImage;
use nalgebra::Isometry3;
use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

/// Chunk compression.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ChunkCompression {
    Zstd,
    Lz4,
    None,
}

/// PNG effort for camera frames: `fast` is what recorders use (the frames decode faster too).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum PngEffort {
    Fast,
    Balanced,
    High,
}

/// How an episode file is written.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct WriterOptions {
    /// Chunk compression (default zstd).
    pub compression: ChunkCompression,
    /// Group messages in chunks (default true). Unchunked files have no compression.
    pub chunked: bool,
    /// Target uncompressed chunk size in bytes (default 4 MiB).
    pub chunk_size_bytes: u64,
    /// Write the summary section: statistics, chunk/attachment/metadata indexes, repeated
    /// schemas and channels, summary offsets (default true).
    pub summary: bool,
    /// PNG effort for camera frames (default fast).
    pub png_effort: PngEffort,
    /// Log time of the episode's first step, ns since the Unix epoch (default
    /// 1 700 000 000 s, a fixed date so files are reproducible).
    pub start_time_ns: u64,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            compression: ChunkCompression::Zstd,
            chunked: true,
            chunk_size_bytes: 4 << 20,
            summary: true,
            png_effort: PngEffort::Fast,
            start_time_ns: 1_700_000_000_000_000_000,
        }
    }
}

/// Encodes an RGB frame as PNG with the chosen effort (no metadata chunks: deterministic).
pub fn encode_png(image: &RgbImage, effort: PngEffort) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut out, image.width, image.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_compression(match effort {
            PngEffort::Fast => png::Compression::Fast,
            PngEffort::Balanced => png::Compression::Balanced,
            PngEffort::High => png::Compression::High,
        });
        let mut writer = encoder.write_header().map_err(|e| e.to_string())?;
        writer
            .write_image_data(&image.data)
            .map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// Writes one episode file message by message, in memory (the summary section is put in a
/// canonical order at the end, which needs the bytes). Times given to its methods are
/// nanoseconds since the episode start.
pub struct EpisodeWriter {
    inner: mcap::Writer<Cursor<Vec<u8>>>,
    file: PathBuf,
    options: WriterOptions,
    channels: BTreeMap<String, u16>,
    sequences: BTreeMap<u16, u32>,
    calibration: CalibrationFile,
    /// The `frame_id` of EE poses and joint states and the parent of camera extrinsics.
    base_frame: String,
}

fn io_error(file: &Path, e: mcap::McapError) -> EpisodeError {
    match e {
        mcap::McapError::Io(source) => EpisodeError::Io {
            file: file.to_path_buf(),
            source,
        },
        other => EpisodeError::Malformed {
            file: file.to_path_buf(),
            detail: format!("MCAP writer: {other}"),
            after: Default::default(),
        },
    }
}

impl EpisodeWriter {
    /// Starts a file; `file` only names it in errors.
    pub fn new(file: &Path, options: &WriterOptions) -> Result<Self, EpisodeError> {
        let compression = match (options.chunked, options.compression) {
            (true, ChunkCompression::Zstd) => Some(mcap::Compression::Zstd),
            (true, ChunkCompression::Lz4) => Some(mcap::Compression::Lz4),
            _ => None,
        };
        let mut mcap_options = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(format!("gra-repro {}", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            .use_chunks(options.chunked)
            .chunk_size(Some(options.chunk_size_bytes.max(1)))
            // Multi-threaded zstd changes the bytes with the core count: stay single-threaded.
            .compression_threads(0)
            .emit_summary_records(options.summary)
            .emit_summary_offsets(options.summary);
        if !options.chunked {
            mcap_options = mcap_options.emit_message_indexes(false);
        }
        let inner = mcap_options
            .create(Cursor::new(Vec::new()))
            .map_err(|e| io_error(file, e))?;
        Ok(Self {
            inner,
            file: file.to_path_buf(),
            options: options.clone(),
            channels: BTreeMap::new(),
            sequences: BTreeMap::new(),
            calibration: CalibrationFile { camera: Vec::new() },
            base_frame: BASE_FRAME.to_string(),
        })
    }

    /// Sets the base frame (default [`BASE_FRAME`]); call it before writing poses or cameras.
    pub fn set_base_frame(&mut self, frame: &str) {
        self.base_frame = frame.to_string();
    }

    fn channel(&mut self, topic: &str, ty: Ros2Type) -> Result<u16, EpisodeError> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let file = self.file.clone();
        let schema = self
            .inner
            .add_schema(
                ty.schema_name(),
                SCHEMA_ENCODING,
                ty.schema_text().as_bytes(),
            )
            .map_err(|e| io_error(&file, e))?;
        let mut metadata = BTreeMap::new();
        if is_latched(topic) {
            metadata.insert(
                QOS_METADATA_KEY.to_string(),
                LATCHED_QOS_PROFILES.to_string(),
            );
        }
        let id = self
            .inner
            .add_channel(schema, topic, MESSAGE_ENCODING, &metadata)
            .map_err(|e| io_error(&file, e))?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn log_time(&self, time_ns: u64) -> u64 {
        self.options.start_time_ns.saturating_add(time_ns)
    }

    fn header(&self, time_ns: u64, frame_id: &str) -> Header {
        Header {
            stamp_ns: self.log_time(time_ns),
            frame_id: frame_id.to_string(),
        }
    }

    /// Writes a raw message on `topic` at `time_ns` (the header stamp inside `data`, if any,
    /// is the caller's).
    pub fn write_message(
        &mut self,
        topic: &str,
        ty: Ros2Type,
        time_ns: u64,
        data: &[u8],
    ) -> Result<(), EpisodeError> {
        let channel_id = self.channel(topic, ty)?;
        let log_time = self.log_time(time_ns);
        let sequence = self.sequences.entry(channel_id).or_insert(0);
        *sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *sequence,
            log_time,
            publish_time: log_time,
        };
        let file = self.file.clone();
        self.inner
            .write_to_known_channel(&header, data)
            .map_err(|e| io_error(&file, e))
    }

    /// A camera frame, PNG-encoded with the writer's effort.
    pub fn write_image(
        &mut self,
        camera: &str,
        time_ns: u64,
        image: &RgbImage,
    ) -> Result<(), EpisodeError> {
        let png = encode_png(image, self.options.png_effort).map_err(|detail| {
            EpisodeError::BadMessage {
                file: self.file.clone(),
                place: Default::default(),
                detail: format!("PNG encoding failed: {detail}"),
            }
        })?;
        self.write_encoded_image(camera, time_ns, "png", &png)
    }

    /// A camera frame already encoded (`format` `png` or `jpeg`).
    pub fn write_encoded_image(
        &mut self,
        camera: &str,
        time_ns: u64,
        format: &str,
        bytes: &[u8],
    ) -> Result<(), EpisodeError> {
        let message = CompressedImage {
            header: self.header(time_ns, &camera_frame(camera)),
            format: format.to_string(),
            data: bytes,
        };
        self.write_message(
            &image_topic(camera),
            Ros2Type::CompressedImage,
            time_ns,
            &message.encode(),
        )
    }

    /// The camera's intrinsics on `camera_info` and extrinsics on `/tf_static`, and its entry
    /// in the calibration attachment.
    pub fn write_camera(
        &mut self,
        camera_name: &str,
        time_ns: u64,
        camera: &Camera,
    ) -> Result<(), EpisodeError> {
        let frame = camera_frame(camera_name);
        let (fx, fy, cx, cy) = (camera.fx, camera.fy, camera.cx, camera.cy);
        let info = CameraInfo {
            header: self.header(time_ns, &frame),
            height: camera.height,
            width: camera.width,
            // ROS names Brown–Conrady with 5 coefficients "plumb_bob".
            distortion_model: "plumb_bob".into(),
            d: camera.distortion.to_vec(),
            k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        };
        self.write_message(
            &camera_info_topic(camera_name),
            Ros2Type::CameraInfo,
            time_ns,
            &info.encode(),
        )?;
        let calibration = CameraCalibration::from_camera(camera_name, camera);
        let transform = TransformStamped {
            header: self.header(time_ns, &self.base_frame),
            child_frame_id: frame,
            translation_m: calibration.translation_m,
            rotation_xyzw: calibration.rotation_xyzw,
        };
        self.write_message(
            TOPIC_TF_STATIC,
            Ros2Type::TfMessage,
            time_ns,
            &encode_tf(&[transform]),
        )?;
        self.calibration.camera.retain(|c| c.name != camera_name);
        self.calibration.camera.push(calibration);
        Ok(())
    }

    /// Joint positions (radians) with their names.
    pub fn write_joint_state(
        &mut self,
        time_ns: u64,
        names: &[String],
        positions_rad: &[f64],
    ) -> Result<(), EpisodeError> {
        let message = JointState {
            header: self.header(time_ns, &self.base_frame),
            name: names.to_vec(),
            position: positions_rad.to_vec(),
            velocity: Vec::new(),
            effort: Vec::new(),
        };
        self.write_message(
            TOPIC_JOINT_STATES,
            Ros2Type::JointState,
            time_ns,
            &message.encode(),
        )
    }

    /// The end-effector (TCP) pose in the base frame.
    #[allow(non_snake_case)]
    pub fn write_ee_pose(
        &mut self,
        time_ns: u64,
        base_T_ee: &Isometry3<f64>,
    ) -> Result<(), EpisodeError> {
        let t = base_T_ee.translation.vector;
        let q = base_T_ee.rotation.into_inner();
        let message = PoseStamped {
            header: self.header(time_ns, &self.base_frame),
            position_m: [t.x, t.y, t.z],
            orientation_xyzw: [q.i, q.j, q.k, q.w],
        };
        self.write_message(
            TOPIC_EE_POSE,
            Ros2Type::PoseStamped,
            time_ns,
            &message.encode(),
        )
    }

    pub fn write_gripper_width(&mut self, time_ns: u64, width_m: f64) -> Result<(), EpisodeError> {
        self.write_message(
            TOPIC_GRIPPER_WIDTH,
            Ros2Type::Float64,
            time_ns,
            &encode_float64(width_m),
        )
    }

    /// The commanded action `[dx, dy, dz, roll, pitch, yaw, gripper]`.
    pub fn write_action(&mut self, time_ns: u64, action: &[f64; 7]) -> Result<(), EpisodeError> {
        self.write_message(
            TOPIC_ACTION,
            Ros2Type::Float64MultiArray,
            time_ns,
            &encode_float64_array(ACTION_LABEL, action),
        )
    }

    /// The URDF text on `/robot_description` (latched: its channel offers transient-local QoS).
    pub fn write_robot_description(
        &mut self,
        time_ns: u64,
        urdf: &str,
    ) -> Result<(), EpisodeError> {
        self.write_message(
            TOPIC_ROBOT_DESCRIPTION,
            Ros2Type::String,
            time_ns,
            &encode_string(urdf),
        )
    }

    /// Link transforms on `topic` (`/tf` or `/tf_static`), all stamped `time_ns`.
    pub fn write_link_transforms(
        &mut self,
        topic: &str,
        time_ns: u64,
        transforms: &[LinkTransform],
    ) -> Result<(), EpisodeError> {
        let messages: Vec<TransformStamped> = transforms
            .iter()
            .map(|t| {
                let v = t.parent_T_child.translation.vector;
                let q = t.parent_T_child.rotation.into_inner();
                TransformStamped {
                    header: self.header(time_ns, &t.parent),
                    child_frame_id: t.child.clone(),
                    translation_m: [v.x, v.y, v.z],
                    rotation_xyzw: [q.i, q.j, q.k, q.w],
                }
            })
            .collect();
        self.write_message(topic, Ros2Type::TfMessage, time_ns, &encode_tf(&messages))
    }

    pub fn write_instruction(&mut self, time_ns: u64, text: &str) -> Result<(), EpisodeError> {
        self.write_message(
            TOPIC_INSTRUCTION,
            Ros2Type::String,
            time_ns,
            &encode_string(text),
        )
    }

    /// Writes the attachments and the metadata record, closes the file and returns its bytes.
    pub fn finish(
        mut self,
        meta: &EpisodeMeta,
        control_hz: f64,
        urdf: Option<&str>,
    ) -> Result<Vec<u8>, EpisodeError> {
        let file = self.file.clone();
        let start = self.options.start_time_ns;
        if let Some(urdf) = urdf {
            self.inner
                .attach(&mcap::Attachment {
                    log_time: start,
                    create_time: start,
                    name: URDF_ATTACHMENT.into(),
                    media_type: URDF_MEDIA_TYPE.into(),
                    data: urdf.as_bytes().into(),
                })
                .map_err(|e| io_error(&file, e))?;
        }
        if !self.calibration.camera.is_empty() {
            self.inner
                .attach(&mcap::Attachment {
                    log_time: start,
                    create_time: start,
                    name: CALIBRATION_ATTACHMENT.into(),
                    media_type: CALIBRATION_MEDIA_TYPE.into(),
                    data: self.calibration.to_toml().into_bytes().into(),
                })
                .map_err(|e| io_error(&file, e))?;
        }
        let metadata = BTreeMap::from([
            ("task".to_string(), meta.task.clone()),
            ("instruction".to_string(), meta.instruction.clone()),
            ("episode_id".to_string(), meta.episode_id.clone()),
            ("success".to_string(), meta.success.to_string()),
            ("control_hz".to_string(), control_hz.to_string()),
            ("layout".to_string(), LAYOUT_VERSION.to_string()),
        ]);
        self.inner
            .write_metadata(&mcap::records::Metadata {
                name: METADATA_NAME.into(),
                metadata,
            })
            .map_err(|e| io_error(&file, e))?;
        self.inner.finish().map_err(|e| io_error(&file, e))?;
        let mut bytes = self.inner.into_inner().into_inner();
        canonicalize_summary(&mut bytes);
        Ok(bytes)
    }
}

/// Puts the schema and channel records that the `mcap` crate repeats in the summary section
/// (in hash-map order, which changes from run to run) in ascending id order, and recomputes
/// the summary CRC of the footer, so identical episodes give identical bytes. Group starts and
/// lengths, hence the summary offset records, are unchanged by sorting within a group.
fn canonicalize_summary(bytes: &mut [u8]) {
    const MAGIC_LEN: usize = 8;
    const FOOTER_LEN: usize = 1 + 8 + 8 + 8 + 4; // opcode, length, two offsets, CRC
    let Some(footer) = bytes.len().checked_sub(MAGIC_LEN + FOOTER_LEN) else {
        return;
    };
    let read_u64 = |b: &[u8], at: usize| {
        let mut a = [0u8; 8];
        a.copy_from_slice(&b[at..at + 8]);
        u64::from_le_bytes(a)
    };
    let summary_start = read_u64(bytes, footer + 9) as usize;
    if summary_start == 0 || summary_start >= footer {
        return;
    }
    // Records of the summary section: (opcode, start, end).
    let mut records = Vec::new();
    let mut at = summary_start;
    while at + 9 <= footer {
        let length = read_u64(bytes, at + 1) as usize;
        let end = at + 9 + length;
        if end > footer {
            return;
        }
        records.push((bytes[at], at, end));
        at = end;
    }
    let mut i = 0;
    while i < records.len() {
        let opcode = records[i].0;
        let mut j = i;
        while j < records.len() && records[j].0 == opcode {
            j += 1;
        }
        // Schema (0x03) and Channel (0x04) records both begin with their u16 id.
        if (opcode == 0x03 || opcode == 0x04) && j - i > 1 {
            let (start, end) = (records[i].1, records[j - 1].2);
            let mut group: Vec<Vec<u8>> = records[i..j]
                .iter()
                .map(|&(_, s, e)| bytes[s..e].to_vec())
                .collect();
            group.sort_by_key(|r| u16::from_le_bytes([r[9], r[10]]));
            bytes[start..end].copy_from_slice(&group.concat());
        }
        i = j;
    }
    // The summary CRC covers the summary section and the footer up to its own field.
    let crc_at = footer + 1 + 8 + 8 + 8;
    let crc = crc32fast::hash(&bytes[summary_start..crc_at]);
    bytes[crc_at..crc_at + 4].copy_from_slice(&crc.to_le_bytes());
}

/// Names of the arm joints when the episode does not carry them: `joint1` … `jointN`.
pub fn default_joint_names(count: usize) -> Vec<String> {
    (1..=count).map(|i| format!("joint{i}")).collect()
}

/// Writes a whole episode on its control clock (every stream at every step); `file` names it
/// in errors. A URDF that describes the arm ([`RobotFrames::from_urdf`]) names the joints,
/// gives the base frame and the link transforms; without one the joints are `joint1…N` in
/// [`BASE_FRAME`] and there is no `/tf`.
fn write_episode_bytes(
    file: &Path,
    episode: &Episode,
    camera_name: &str,
    options: &WriterOptions,
) -> Result<Vec<u8>, EpisodeError> {
    let mut writer = EpisodeWriter::new(file, options)?;
    let joint_count = episode
        .steps
        .first()
        .map_or(0, |s| s.joint_positions_rad.len());
    let robot = episode
        .urdf
        .as_deref()
        .and_then(|urdf| RobotFrames::from_urdf(urdf, joint_count));
    if let Some(urdf) = &episode.urdf {
        writer.write_robot_description(0, urdf)?;
    }
    let names = match &robot {
        Some(robot) => {
            writer.set_base_frame(robot.base_frame());
            writer.write_link_transforms(TOPIC_TF_STATIC, 0, &robot.fixed_transforms())?;
            robot.joint_names()
        }
        None => default_joint_names(joint_count),
    };
    writer.write_camera(camera_name, 0, &episode.camera)?;
    writer.write_instruction(0, &episode.meta.instruction)?;
    for step in &episode.steps {
        let t = step.time_ns;
        let arm = &step.joint_positions_rad;
        writer.write_image(camera_name, t, &step.image)?;
        match &robot {
            Some(robot) => {
                let positions = robot.joint_positions(arm, step.gripper_width_m);
                writer.write_joint_state(t, &names, &positions)?;
                let moving = robot.moving_transforms(arm, step.gripper_width_m);
                writer.write_link_transforms(TOPIC_TF, t, &moving)?;
            }
            None => writer.write_joint_state(t, &names, arm)?,
        }
        writer.write_ee_pose(t, &step.ee_pose)?;
        writer.write_gripper_width(t, step.gripper_width_m)?;
        writer.write_action(t, &step.action)?;
    }
    writer.finish(&episode.meta, episode.control_hz, episode.urdf.as_deref())
}

/// Writes a whole episode to `path` (created or replaced).
pub fn write_episode(
    path: &Path,
    episode: &Episode,
    camera_name: &str,
    options: &WriterOptions,
) -> Result<(), EpisodeError> {
    let io = |source| EpisodeError::Io {
        file: path.to_path_buf(),
        source,
    };
    let bytes = write_episode_bytes(path, episode, camera_name, options)?;
    std::fs::write(path, bytes).map_err(io)
}

/// Writes a whole episode into memory.
pub fn episode_to_mcap_bytes(
    episode: &Episode,
    camera_name: &str,
    options: &WriterOptions,
) -> Result<Vec<u8>, EpisodeError> {
    write_episode_bytes(Path::new("<memory>"), episode, camera_name, options)
}

#[cfg(test)]
mod tests;
