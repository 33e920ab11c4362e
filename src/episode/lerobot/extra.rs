//! `meta/gra_repro.toml`: what an episode carries that LeRobot has no field for, so that reading
//! a dataset back gives the episodes it was written from: the control rate (LeRobot's `fps` is
//! an integer), each episode's id, task identifier, success flag, calibrated camera and URDF,
//! and the camera and horizon K the `observation.waypoints` feature was computed with.
//!
//! TOML, not JSON, because its numbers round-trip exactly (a float is written with the
//! shortest digits that parse back to the same bits, and read with the standard library's
//! correctly rounded parser); LeRobot never opens the file (its reader reads `info.json`,
//! `stats.json`, `tasks.parquet` and `meta/episodes/` by name).

use crate::camera::Camera;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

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
    pub waypoint_camera: CameraRecord,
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
    pub camera: CameraRecord,
    /// Index into [`GraReproExtra::urdf`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub urdf: Option<usize>,
}

/// A pinhole camera exactly as held in memory: intrinsics in pixels, Brown–Conrady distortion
/// `[k1, k2, p1, p2, k3]`, `base_T_camera` as translation (m) and quaternion `[x, y, z, w]`
/// (stored as is, not re-normalized, so the pose comes back bit for bit).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraRecord {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: [f64; 5],
    pub translation_m: [f64; 3],
    pub rotation_xyzw: [f64; 4],
}

impl CameraRecord {
    pub fn from_camera(camera: &Camera) -> Self {
        let t = camera.base_T_camera.translation.vector;
        let q = camera.base_T_camera.rotation.into_inner();
        Self {
            width: camera.width,
            height: camera.height,
            fx: camera.fx,
            fy: camera.fy,
            cx: camera.cx,
            cy: camera.cy,
            distortion: camera.distortion,
            translation_m: [t.x, t.y, t.z],
            rotation_xyzw: [q.i, q.j, q.k, q.w],
        }
    }

    /// The camera, or a description of what is wrong (a zero or non-unit quaternion, a value
    /// that is not finite).
    pub fn to_camera(&self) -> Result<Camera, String> {
        let values = [self.fx, self.fy, self.cx, self.cy]
            .into_iter()
            .chain(self.distortion)
            .chain(self.translation_m)
            .chain(self.rotation_xyzw);
        if values.into_iter().any(|v| !v.is_finite()) {
            return Err("holds a value that is not a finite number".into());
        }
        let [x, y, z, w] = self.rotation_xyzw;
        let q = Quaternion::new(w, x, y, z);
        if (q.norm() - 1.0).abs() > 1e-6 {
            return Err(format!(
                "rotation_xyzw {:?} is not a unit quaternion (norm {})",
                self.rotation_xyzw,
                q.norm()
            ));
        }
        let [tx, ty, tz] = self.translation_m;
        Ok(Camera {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            distortion: self.distortion,
            base_T_camera: Isometry3::from_parts(
                Translation3::new(tx, ty, tz),
                UnitQuaternion::new_unchecked(q),
            ),
        })
    }
}
