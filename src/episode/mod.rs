//! Teleoperation episodes. Two sides around one in-memory form:
//!
//! - [`recording`]: robot logs on disk. MCAP files and rosbag2 folders read in one streaming
//!   pass through a mapping (which topic plays which role) and written with deterministic
//!   bytes; CDR and the ROS 2 messages, joint selection, TF and calibration, resampling onto
//!   the control clock, `episode check` and `episode info`.
//! - [`dataset`]: what training reads. Rows of frame, chunk, waypoints and state; action
//!   chunks and OpenVLA-OFT's normalization; the real and generated training datasets and their
//!   binary file; episode-level splits; LeRobot datasets in and out.
//!
//! Both share what is here: an [`Episode`] on the control clock, its [`EpisodeError`], and a
//! deterministic [`synthetic`] episode for tests and benchmarks. The re-exports below are the
//! names other layers use, so they do not depend on which side a type lives on.

pub mod dataset;
pub mod error;
pub mod recording;
pub mod synthetic;

pub use dataset::{
    ActionStats, ChunkParams, DatasetInfo, DatasetKind, EpisodeSplit, GripperMode,
    NormalizationParams, RealDataset, RealDatasetParams, SynDataset, SynDatasetParams, SynVideo,
    TailRule, TrainingDataset, build_real_dataset, build_syn_dataset, episode_delta_actions,
    split_episodes,
};
pub use dataset::{action_chunks, action_normalization, frame_resize, proprio};
pub use error::{EpisodeError, LogPlace};
pub use recording::{
    CheckReport, ChunkCompression, EpisodeMapping, EpisodeWriter, FrameUse, GapPolicy,
    Interpolation, McapInfo, PngEffort, Problem, ReadOptions, ReadReport, ReadSetup, ResampleRule,
    WriterOptions, check_episode, check_episode_bytes, check_recording, episode_to_mcap_bytes,
    mcap_info, mcap_info_bytes, read_episode, read_episode_bytes, read_recording, write_episode,
};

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
