//! Teleoperation episodes: the in-memory form of one episode on the control clock, its MCAP
//! layout, actions, normalization, chunks and training datasets.

pub mod action_chunks;
pub mod action_normalization;
pub mod calibration_check;
pub mod calibration_file;
pub mod cdr;
pub mod dataset_split;
pub mod episode_check;
pub mod error;
pub mod frame_codec;
pub mod frame_resize;
pub mod hamer_import;
pub mod joint_selection;
pub mod layout;
pub mod lerobot;
pub mod mapping;
pub mod mcap_info;
pub mod mcap_reader;
pub mod mcap_scan;
pub mod mcap_writer;
pub mod proprio;
pub mod real_dataset;
pub mod recording;
pub mod resample;
pub mod robot_frames;
pub mod ros2_messages;
pub mod rosbag2_folder;
pub mod syn_dataset;
pub mod synthetic;
pub mod tf_tree;
pub mod training_dataset;

pub use action_chunks::{ChunkParams, TailRule, episode_delta_actions};
pub use action_normalization::{ActionStats, GripperMode, NormalizationParams};
pub use dataset_split::{EpisodeSplit, split_episodes};
pub use episode_check::{
    CheckReport, Problem, check_episode, check_episode_bytes, check_recording,
};
pub use error::{EpisodeError, LogPlace};
pub use hamer_import::{HamerImportParams, ImportedHandVideo, import_hamer_dir};
pub use mapping::EpisodeMapping;
pub use mcap_info::{McapInfo, mcap_info, mcap_info_bytes};
pub use mcap_reader::{
    GapPolicy, ReadOptions, ReadReport, ReadSetup, read_episode, read_episode_bytes, read_recording,
};
pub use mcap_writer::{
    ChunkCompression, EpisodeWriter, PngEffort, WriterOptions, episode_to_mcap_bytes, write_episode,
};
pub use real_dataset::{RealDatasetParams, build_real_dataset};
pub use resample::{Interpolation, ResampleRule};
pub use syn_dataset::{SynDatasetParams, SynVideo, build_syn_dataset};
pub use training_dataset::{DatasetInfo, DatasetKind, RealDataset, SynDataset, TrainingDataset};

use crate::camera::Camera;
use crate::image::RgbImage;
use nalgebra::Isometry3;

/// What an episode is about, stored as MCAP metadata.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeMeta {
    /// Task identifier, e.g. `cube_pad`.
    pub task: String,
    /// The natural-language instruction given to the policy.
    pub instruction: String,
    /// Unique within a dataset, e.g. `cube_pad-0007`.
    pub episode_id: String,
    /// Whether the operator completed the task.
    pub success: bool,
}

/// One control step (10 Hz by default): what the robot saw and did at `time_ns`.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeStep {
    /// Log time in nanoseconds since the episode's first step.
    pub time_ns: u64,
    /// The third-person camera frame.
    pub image: RgbImage,
    /// Joint positions (radians for revolute joints), arm joints in chain order.
    pub joint_positions_rad: Vec<f64>,
    /// End-effector (TCP) pose in the robot base frame.
    pub ee_pose: Isometry3<f64>,
    /// Measured gripper opening (distance between the fingers), metres.
    pub gripper_width_m: f64,
    /// The command issued at this step: `[dx, dy, dz, roll, pitch, yaw, gripper]` in the base
    /// frame (metres, radians; gripper 1 = open, 0 = closed).
    pub action: [f64; 7],
}

/// One episode resampled onto the control clock.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub meta: EpisodeMeta,
    pub camera: Camera,
    /// The URDF the episode was recorded with, as text (an MCAP attachment).
    pub urdf: Option<String>,
    pub control_hz: f64,
    pub steps: Vec<EpisodeStep>,
}
