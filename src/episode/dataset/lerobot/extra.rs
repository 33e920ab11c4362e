//! `meta/gra_repro.toml`: what an episode carries that LeRobot has no field for, so that reading
//! a dataset back gives the episodes it was written from: the control rate (LeRobot's `fps` is
//! an integer), each episode's id, task identifier, success flag, calibrated camera and URDF,
//! and the camera and horizon K the `observation.waypoints` feature was computed with.
//!
//! TOML, not JSON, because its numbers round-trip exactly (a float is written with the
//! shortest digits that parse back to the same bits, and read with the standard library's
//! correctly rounded parser); LeRobot never opens the file (its reader reads `info.json`,
//! `stats.json`, `tasks.parquet` and `meta/episodes/` by name).

use crate::episode::recording::calibration_file::CameraCalibration;

/// The layout tag of the file.
pub const EXTRA_FORMAT: &str = "gra-repro-lerobot/1";

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraReproExtra {
    /// [`EXTRA_FORMAT`].
    pub format: String,
    /// The camera whose frames are `observation.images.<camera>`.
    pub camera_name: String,
    pub control_hz: f64,
    /// K of `observation.waypoints` (2K numbers per frame).
    pub waypoint_horizon: usize,
    /// The camera the waypoints were projected through (the recipe's).
    pub waypoint_camera: CameraCalibration,
    /// Distinct URDF texts, referred to by index from the episodes.
    #[serde(default)]
    pub urdf: Vec<String>,
    pub episode: Vec<EpisodeRecord>,
}

/// One episode's metadata, in `episode_index` order.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeRecord {
    pub episode_index: usize,
    pub episode_id: String,
    /// Task identifier, e.g. `cube_pad` (LeRobot's task is the instruction text).
    pub task: String,
    pub success: bool,
    /// The calibration recorded with the episode.
    pub camera: CameraCalibration,
    /// Index into [`GraReproExtra::urdf`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub urdf: Option<usize>,
}
