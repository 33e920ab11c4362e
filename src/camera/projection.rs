//! Projection of base-frame points into the image and back. Pinhole with Brown–Conrady
//! distortion in OpenCV's convention (OpenCV docs, "Camera Calibration and 3D Reconstruction"):
//!   (X, Y, Z) = camera_T_base · p,  x = X/Z,  y = Y/Z,  r² = x² + y²,
//!   x_d = x(1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²),
//!   y_d = y(1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2y²) + 2 p2 x y,
//!   u = fx x_d + cx,  v = fy y_d + cy   (pixels; (0, 0) is the centre of the top-left pixel).
//! [`brown_conrady`] is the one implementation of the distortion (the renderer's f32 inner
//! loop calls it too). Points with Z ≤ `MIN_DEPTH_M` are `Projection::Behind` and get no pixel.
//!
//! **Normalized image coordinates** (the waypoints y_t, the EE position of a training row, the
//! overlays): n = ((u + ½)/W, (v + ½)/H), so the image's outer edges lie at 0 and 1 and the
//! centre of pixel (i, j) at ((i + ½)/W, (j + ½)/H). Resizing a camera keeps pixel centres
//! aligned (`world::render::camera_at_resolution`: c' = (c + ½)s − ½), so a point has the same
//! normalized coordinates at every resolution of the same camera. [`pixel_to_normalized`] and
//! [`normalized_to_pixel`] are the only conversions; docs/formats.md refers here.

use super::Camera;
use nalgebra::{Matrix2, Point3, RealField, Vector2, Vector3};

/// Points closer to the image plane than this (metres along the optical axis) are "behind".
pub const MIN_DEPTH_M: f64 = 1e-6;

/// Where a point lands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// In front of the camera: image coordinates (pixels or normalized, per the method), which
    /// may lie outside the image.
    InFront([f64; 2]),
    /// On or behind the image plane: no projection.
    Behind,
}

impl Projection {
    pub fn coordinates(self) -> Option<[f64; 2]> {
        match self {
            Projection::InFront(uv) => Some(uv),
            Projection::Behind => None,
        }
    }
}

impl Camera {
    /// Base-frame point → camera optical frame.
    pub fn to_camera_frame(&self, point_base: &Point3<f64>) -> Point3<f64> {
        self.base_T_camera.inverse_transform_point(point_base)
    }

    /// Base-frame point → pixel (u, v). Non-finite points are `Behind` (they have no pixel).
    pub fn project_pixel(&self, point_base: &Point3<f64>) -> Projection {
        self.project_camera_point(&self.to_camera_frame(point_base))
    }

    /// Base-frame point → normalized image coordinates (module doc).
    pub fn project_normalized(&self, point_base: &Point3<f64>) -> Projection {
        match self.project_pixel(point_base) {
            Projection::InFront(pixel) => {
                Projection::InFront(pixel_to_normalized(pixel, self.width, self.height))
            }
            Projection::Behind => Projection::Behind,
        }
    }

    /// Pixels of many base-frame points (`camera project --points`): `None` for points at or
    /// behind the camera.
    pub fn project_points_pixel(&self, points_base: &[[f64; 3]]) -> Vec<Option<[f64; 2]>> {
        points_base
            .iter()
            .map(|p| self.project_pixel(&Point3::from(*p)).coordinates())
            .collect()
    }

    /// Camera-frame point → pixel.
    pub fn project_camera_point(&self, point_camera: &Point3<f64>) -> Projection {
        // NaN depth (a non-finite point) also lands here.
        if point_camera.z.is_nan() || point_camera.z <= MIN_DEPTH_M {
            return Projection::Behind;
        }
        let distorted = self.distort(&Vector2::new(
            point_camera.x / point_camera.z,
            point_camera.y / point_camera.z,
        ));
        Projection::InFront([
            self.fx * distorted.x + self.cx,
            self.fy * distorted.y + self.cy,
        ])
    }

    /// Whether a pixel lies inside the image (centres of the border pixels included, with the
    /// half-pixel beyond them).
    pub fn contains_pixel(&self, [u, v]: [f64; 2]) -> bool {
        u >= -0.5
            && v >= -0.5
            && u < f64::from(self.width) - 0.5
            && v < f64::from(self.height) - 0.5
    }

    /// Brown–Conrady distortion of ideal normalized coordinates (formula in the module doc).
    pub fn distort(&self, xy: &Vector2<f64>) -> Vector2<f64> {
        let [x, y] = brown_conrady(self.distortion, [xy.x, xy.y]);
        Vector2::new(x, y)
    }

    /// ∂distort/∂(x, y), for Newton's method in `undistort`.
    fn distortion_jacobian(&self, xy: &Vector2<f64>) -> Matrix2<f64> {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let (x, y) = (xy.x, xy.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        // d radial / d r² = k1 + 2 k2 r² + 3 k3 r⁴; d r²/dx = 2x.
        let slope = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
        let (dr_dx, dr_dy) = (2.0 * x * slope, 2.0 * y * slope);
        Matrix2::new(
            radial + x * dr_dx + 2.0 * p1 * y + 6.0 * p2 * x,
            x * dr_dy + 2.0 * p1 * x + 2.0 * p2 * y,
            y * dr_dx + 2.0 * p1 * x + 2.0 * p2 * y,
            radial + y * dr_dy + 6.0 * p1 * y + 2.0 * p2 * x,
        )
    }

    /// Inverts `distort` by Newton's method from the distorted point (converges in a few
    /// iterations inside the image for D435-like lenses); returns ideal normalized coordinates.
    pub fn undistort(&self, distorted: &Vector2<f64>) -> Vector2<f64> {
        let mut xy = *distorted;
        for _ in 0..50 {
            let residual = self.distort(&xy) - distorted;
            if residual.norm() < 1e-15 {
                break;
            }
            let Some(inverse) = self.distortion_jacobian(&xy).try_inverse() else {
                break;
            };
            xy -= inverse * residual;
        }
        xy
    }

    /// Pixel → unit ray direction in the camera frame (through the undistorted point).
    pub fn pixel_ray_camera(&self, [u, v]: [f64; 2]) -> Vector3<f64> {
        let ideal = self.undistort(&Vector2::new(
            (u - self.cx) / self.fx,
            (v - self.cy) / self.fy,
        ));
        Vector3::new(ideal.x, ideal.y, 1.0).normalize()
    }

    /// Pixel and depth along the optical axis (Z, metres) → base-frame point.
    pub fn unproject(&self, pixel: [f64; 2], depth_m: f64) -> Point3<f64> {
        let ray = self.pixel_ray_camera(pixel);
        let point_camera = Point3::from(ray * (depth_m / ray.z));
        self.base_T_camera * point_camera
    }
}

/// Brown–Conrady distortion [k1, k2, p1, p2, k3] of the ideal coordinates (x, y) = (X/Z, Y/Z)
/// (formula in the module doc), in f64 for the geometry and in f32 for the renderer's inner
/// loop. With all coefficients 0 it returns (x, y) unchanged in value.
#[inline]
pub fn brown_conrady<T: RealField + Copy>(distortion: [T; 5], [x, y]: [T; 2]) -> [T; 2] {
    let [k1, k2, p1, p2, k3] = distortion;
    let (one, two) = (T::one(), T::one() + T::one());
    let r2 = x * x + y * y;
    let radial = one + r2 * (k1 + r2 * (k2 + r2 * k3));
    [
        x * radial + two * p1 * x * y + p2 * (r2 + two * x * x),
        y * radial + p1 * (r2 + two * y * y) + two * p2 * x * y,
    ]
}

/// Pixel (u, v) of a `width` × `height` image → normalized image coordinates (module doc).
pub fn pixel_to_normalized([u, v]: [f64; 2], width: u32, height: u32) -> [f64; 2] {
    [(u + 0.5) / f64::from(width), (v + 0.5) / f64::from(height)]
}

/// Normalized image coordinates → pixel (u, v) of a `width` × `height` image (module doc).
pub fn normalized_to_pixel([x, y]: [f64; 2], width: u32, height: u32) -> [f64; 2] {
    [x * f64::from(width) - 0.5, y * f64::from(height) - 0.5]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::look_at;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn distorted_camera() -> Camera {
        Camera {
            width: 640,
            height: 480,
            fx: 612.0,
            fy: 611.0,
            cx: 321.5,
            cy: 238.7,
            distortion: [0.12, -0.25, 0.001, -0.0015, 0.09],
            base_T_camera: look_at(
                &Point3::new(1.2, -0.6, 0.7),
                &Point3::new(0.4, 0.0, 0.1),
                &Vector3::z(),
            )
            .unwrap(),
        }
    }

    #[test]
    fn pixel_and_depth_round_trip_through_distortion() {
        let camera = distorted_camera();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..2000 {
            let pixel = [rng.random_range(0.0..640.0), rng.random_range(0.0..480.0)];
            let depth = rng.random_range(0.3..3.0);
            let point = camera.unproject(pixel, depth);
            let back = camera.project_pixel(&point).coordinates().unwrap();
            assert!(
                (back[0] - pixel[0]).abs() < 1e-9 && (back[1] - pixel[1]).abs() < 1e-9,
                "{pixel:?} → {back:?}"
            );
            assert!((camera.to_camera_frame(&point).z - depth).abs() < 1e-9);
        }
    }

    #[test]
    fn distortion_matches_a_hand_computed_value_and_its_jacobian() {
        let camera = distorted_camera();
        let xy = Vector2::new(0.3, -0.2);
        // r² = 0.13; radial = 1 + 0.12·0.13 − 0.25·0.0169 + 0.09·0.002197 = 1.01137773
        let radial = 1.0 + 0.12 * 0.13 - 0.25 * 0.0169 + 0.09 * 0.002197;
        let expected_x = 0.3 * radial + 2.0 * 0.001 * 0.3 * -0.2 - 0.0015 * (0.13 + 2.0 * 0.09);
        let expected_y = -0.2 * radial + 0.001 * (0.13 + 2.0 * 0.04) + 2.0 * -0.0015 * 0.3 * -0.2;
        let got = camera.distort(&xy);
        assert!((got.x - expected_x).abs() < 1e-15 && (got.y - expected_y).abs() < 1e-15);
        let h = 1e-7;
        let jacobian = camera.distortion_jacobian(&xy);
        for axis in 0..2 {
            let mut moved = xy;
            moved[axis] += h;
            let numeric = (camera.distort(&moved) - got) / h;
            assert!((numeric - jacobian.column(axis)).norm() < 1e-6);
        }
    }

    #[test]
    fn points_behind_the_camera_are_reported() {
        let camera = distorted_camera();
        let eye = camera.base_T_camera.translation.vector;
        let forward = camera.base_T_camera.rotation * Vector3::z();
        assert_eq!(
            camera.project_pixel(&Point3::from(eye - forward * 0.5)),
            Projection::Behind
        );
        assert_eq!(camera.project_pixel(&Point3::from(eye)), Projection::Behind);
        assert_eq!(
            camera.project_normalized(&Point3::new(f64::NAN, 0.0, 0.0)),
            Projection::Behind
        );
        let ahead = camera
            .project_normalized(&Point3::from(eye + forward))
            .coordinates()
            .unwrap();
        assert!(
            (ahead[0] - 322.0 / 640.0).abs() < 1e-12 && (ahead[1] - 239.2 / 480.0).abs() < 1e-12
        );
    }

    #[test]
    fn normalized_coordinates_span_the_image_and_invert() {
        assert_eq!(pixel_to_normalized([-0.5, 479.5], 640, 480), [0.0, 1.0]);
        assert_eq!(pixel_to_normalized([319.5, 239.5], 640, 480), [0.5, 0.5]);
        assert_eq!(normalized_to_pixel([0.5, 0.5], 64, 64), [31.5, 31.5]);
        let camera = distorted_camera();
        let point = camera.unproject([100.25, 300.75], 1.3);
        let n = camera.project_normalized(&point).coordinates().unwrap();
        let pixel = normalized_to_pixel(n, 640, 480);
        assert!((pixel[0] - 100.25).abs() < 1e-9 && (pixel[1] - 300.75).abs() < 1e-9);
    }

    #[test]
    fn the_f32_distortion_is_the_f64_one_in_f32() {
        let k = [0.12, -0.25, 0.001, -0.0015, 0.09];
        let [x, y] = brown_conrady(k, [0.3, -0.2]);
        let [xf, yf] = brown_conrady(k.map(|c| c as f32), [0.3f32, -0.2]);
        assert!((f64::from(xf) - x).abs() < 1e-6 && (f64::from(yf) - y).abs() < 1e-6);
        assert_eq!(brown_conrady([0.0; 5], [0.3, -0.0]), [0.3, 0.0]);
    }
}
