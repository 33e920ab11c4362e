//! Pinhole camera with Brown–Conrady distortion, calibrated in the robot base frame: the
//! camera file (`camera_file`), projection and undistortion (`projection`), calibration from
//! end-effector detections (`calibration`) and a look-at pose helper (`look_at`).
//!
//! Conventions: OpenCV optical frame (x right, y down, z forward); pixel (0, 0) is the centre of
//! the top-left pixel; `base_T_camera` maps camera-frame points to the base frame (metres).

pub mod calibration;
pub mod camera_file;
pub mod error;
pub mod look_at;
pub mod projection;

pub use calibration::{CalibrationParams, CalibrationResult, calibrate};
pub use error::CameraError;
pub use look_at::look_at;
pub use projection::{Projection, brown_conrady, normalized_to_pixel, pixel_to_normalized};

use nalgebra::Isometry3;

/// The shipped third-person camera file (`cameras/d435_third_person.toml`), embedded so the
/// simulator needs no file; parse it with `Camera::from_toml_str`.
pub const D435_THIRD_PERSON_TOML: &str = include_str!("../../cameras/d435_third_person.toml");

/// A calibrated camera: intrinsics, distortion `[k1, k2, p1, p2, k3]` (OpenCV order) and the
/// pose of its optical frame in the robot base frame.
#[derive(Clone, Debug, PartialEq)]
#[allow(non_snake_case)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: [f64; 5],
    pub base_T_camera: Isometry3<f64>,
}
