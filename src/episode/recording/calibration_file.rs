//! The calibration TOML stored as the `calibration.toml` attachment of an episode: one
//! `[[camera]]` table per camera with its intrinsics (pixels), Brown–Conrady distortion
//! `[k1, k2, p1, p2, k3]` and `base_T_camera` as a translation (metres) and a unit quaternion
//! `[x, y, z, w]`. It duplicates what `camera_info` + `/tf_static` carry so that tools which do
//! not decode ROS messages still find the calibration; `check` verifies the two agree.

use crate::camera::Camera;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// One camera of the calibration file.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraCalibration {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// `[k1, k2, p1, p2, k3]` (OpenCV order).
    pub distortion: [f64; 5],
    /// `base_T_camera` translation, metres.
    pub translation_m: [f64; 3],
    /// `base_T_camera` rotation, unit quaternion `[x, y, z, w]`.
    pub rotation_xyzw: [f64; 4],
}

/// The whole attachment.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFile {
    pub camera: Vec<CameraCalibration>,
}

impl CameraCalibration {
    pub fn from_camera(name: &str, camera: &Camera) -> Self {
        let q = camera.base_T_camera.rotation.into_inner();
        let t = camera.base_T_camera.translation.vector;
        Self {
            name: name.to_string(),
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

    /// The camera with the quaternion exactly as stored (not re-normalized, so a camera written
    /// by [`Self::from_camera`] comes back bit for bit), or what is wrong: a value that is not
    /// finite, a quaternion off unit norm by more than 1e-6.
    pub fn to_camera_as_stored(&self) -> Result<Camera, String> {
        if !self.all_finite() {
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
        let pose = Isometry3::from_parts(
            Translation3::new(tx, ty, tz),
            UnitQuaternion::new_unchecked(q),
        );
        Ok(self.camera_at(pose))
    }

    /// The camera, or `None` when the quaternion is zero or a value is not finite.
    pub fn to_camera(&self) -> Option<Camera> {
        if !self.all_finite() {
            return None;
        }
        Some(self.camera_at(isometry(self.translation_m, self.rotation_xyzw)?))
    }

    fn all_finite(&self) -> bool {
        [self.fx, self.fy, self.cx, self.cy]
            .into_iter()
            .chain(self.distortion)
            .chain(self.translation_m)
            .chain(self.rotation_xyzw)
            .all(f64::is_finite)
    }

    /// The camera of these intrinsics placed at `pose` (base_T_camera).
    fn camera_at(&self, pose: Isometry3<f64>) -> Camera {
        Camera {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            distortion: self.distortion,
            base_T_camera: pose,
        }
    }
}

/// An isometry from a translation and an `[x, y, z, w]` quaternion (normalized); `None` for a
/// zero or non-finite quaternion.
pub fn isometry(translation_m: [f64; 3], rotation_xyzw: [f64; 4]) -> Option<Isometry3<f64>> {
    let [x, y, z, w] = rotation_xyzw;
    let q = Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if !norm.is_finite() || norm < 1e-9 || translation_m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(translation_m[0], translation_m[1], translation_m[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

impl CalibrationFile {
    pub fn to_toml(&self) -> String {
        // Serializing plain numbers and strings cannot fail; an empty string is never written
        // because the writer always has at least one camera.
        toml::to_string(self).unwrap_or_default()
    }
    pub fn from_toml(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip_keeps_the_camera() {
        let camera = Camera {
            width: 640,
            height: 480,
            fx: 610.0,
            fy: 611.0,
            cx: 320.5,
            cy: 239.5,
            distortion: [0.01, -0.02, 0.0, 0.0, 0.0],
            base_T_camera: isometry([1.0, 0.2, 0.6], [0.1, 0.8, -0.5, 0.2]).unwrap(),
        };
        let file = CalibrationFile {
            camera: vec![CameraCalibration::from_camera("third_person", &camera)],
        };
        let back = CalibrationFile::from_toml(&file.to_toml()).unwrap();
        let got = back.camera[0].to_camera().unwrap();
        assert_eq!(got.fx, 610.0);
        assert!(
            (got.base_T_camera.to_homogeneous() - camera.base_T_camera.to_homogeneous()).norm()
                < 1e-12
        );
        assert!(isometry([0.0; 3], [0.0; 4]).is_none());
    }
}
