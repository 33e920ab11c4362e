//! The recorded calibration (camera_info + TF) against the recipe's camera file: the
//! waypoints y^r are projected with the recipe's camera onto the recorded frames, so the two
//! must describe one camera. Intrinsics are compared after scaling the recording to the recipe
//! camera's resolution (gra-repro records at the model's input size, and a user may record at
//! another resolution of the same sensor), with the pixel-centre convention of
//! `world::render::camera_at_resolution`; extrinsics by the distance between the two camera
//! positions and the angle between the two orientations. Tolerances: [`CalibrationTolerance`].

use super::mapping::CalibrationTolerance;
use crate::camera::Camera;

/// |difference| ≤ allowed; a NaN is never within.
fn within(difference: f64, allowed: f64) -> bool {
    difference.abs() <= allowed
}

/// Every disagreement above the tolerance, one sentence each (empty: the same camera).
pub fn compare_cameras(
    recorded: &Camera,
    recipe: &Camera,
    tolerance: &CalibrationTolerance,
) -> Vec<String> {
    let mut out = Vec::new();
    // Each axis scales on its own: gra-repro renders square model inputs from 4:3 cameras.
    let sx = recipe.width as f64 / recorded.width as f64;
    let sy = recipe.height as f64 / recorded.height as f64;
    let scaled = [
        (
            "fx",
            recorded.fx * sx,
            recipe.fx,
            tolerance.focal_relative * recipe.fx,
        ),
        (
            "fy",
            recorded.fy * sy,
            recipe.fy,
            tolerance.focal_relative * recipe.fy,
        ),
        (
            "cx",
            (recorded.cx + 0.5) * sx - 0.5,
            recipe.cx,
            tolerance.principal_point_relative * recipe.width as f64,
        ),
        (
            "cy",
            (recorded.cy + 0.5) * sy - 0.5,
            recipe.cy,
            tolerance.principal_point_relative * recipe.height as f64,
        ),
    ];
    for (name, got, want, allowed) in scaled {
        if !within(got - want, allowed) {
            out.push(format!(
                "intrinsic {name} is {got:.2} px (at the recipe's {}×{}), the recipe's camera \
                 says {want:.2} px (tolerance {allowed:.2} px)",
                recipe.width, recipe.height
            ));
        }
    }
    for (i, (got, want)) in recorded
        .distortion
        .iter()
        .zip(&recipe.distortion)
        .enumerate()
    {
        if !within(got - want, tolerance.distortion) {
            out.push(format!(
                "distortion coefficient {} is {got:.4}, the recipe's camera says {want:.4} \
                 (tolerance {})",
                ["k1", "k2", "p1", "p2", "k3"][i],
                tolerance.distortion
            ));
        }
    }
    let recorded_pose = recorded.base_T_camera;
    let recipe_pose = recipe.base_T_camera;
    let distance = (recorded_pose.translation.vector - recipe_pose.translation.vector).norm();
    if !within(distance, tolerance.translation_m) {
        let t = recorded_pose.translation.vector;
        let r = recipe_pose.translation.vector;
        out.push(format!(
            "the camera sits at ({:.3}, {:.3}, {:.3}) m in the base frame, the recipe's camera \
             at ({:.3}, {:.3}, {:.3}) m: {distance:.3} m apart (tolerance {} m)",
            t.x, t.y, t.z, r.x, r.y, r.z, tolerance.translation_m
        ));
    }
    let angle = recorded_pose.rotation.angle_to(&recipe_pose.rotation);
    if !within(angle, tolerance.rotation_rad) {
        out.push(format!(
            "the camera is turned {angle:.3} rad ({:.1}°) from the recipe's camera (tolerance \
             {} rad)",
            angle.to_degrees(),
            tolerance.rotation_rad
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    fn camera(text: &str) -> Camera {
        Camera::from_toml_str(text, "camera.toml").unwrap()
    }

    #[test]
    fn a_scaled_copy_agrees_and_another_camera_does_not() {
        let d435 = camera(include_str!("../../../cameras/d435_third_person.toml"));
        let sim = camera(include_str!("../../../cameras/sim_overview.toml"));
        for (width, height) in [(64, 48), (32, 32)] {
            let small = crate::world::render::camera_at_resolution(&d435, width, height);
            assert!(compare_cameras(&small, &d435, &CalibrationTolerance::default()).is_empty());
        }
        let problems = compare_cameras(&d435, &sim, &CalibrationTolerance::default());
        assert!(problems.iter().any(|p| p.contains("fx")), "{problems:?}");
        assert!(problems.iter().any(|p| p.contains("apart")), "{problems:?}");
    }
}
