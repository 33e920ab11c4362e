//! `geometry.calibrate`: base_T_camera (and optionally the intrinsics) from end-effector
//! positions and their pixel detections. Inputs: `correspondences`, JSON
//! `{"points_base_m": [[x, y, z], …], "pixels": [[u, v], …]}` (`docs/formats.md` §11), and
//! `camera`, a camera file giving the image size, intrinsics and distortion. Outputs: `camera`,
//! the calibrated camera file (TOML), and `report`, the reprojection RMSE and residuals.

use crate::artifact_formats::sources::camera_from_bytes;
use crate::camera::{CalibrationParams, calibrate};
use crate::engine::op::{OpError, Signature, TypedOp};
use crate::engine::run_context::RunContext;
use nalgebra::Point3;

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Correspondences {
    points_base_m: Vec<[f64; 3]>,
    pixels: Vec<[f64; 2]>,
}

pub struct Calibrate;

impl TypedOp for Calibrate {
    type Params = CalibrationParams;
    const NAME: &'static str = "geometry.calibrate";
    const VERSION: u32 = 1;
    const SUMMARY: &'static str =
        "EE positions + pixel detections → calibrated camera file and RMSE (`camera`, `report`)";

    fn fingerprint() -> &'static str {
        crate::code_fingerprint!()
    }

    fn signature(_params: &CalibrationParams) -> Signature {
        Signature::new(&["correspondences", "camera"], &["camera", "report"])
            .files(&[("camera", "toml"), ("report", "json")])
    }

    fn run(params: &CalibrationParams, context: &mut RunContext<'_>) -> Result<(), OpError> {
        let initial = camera_from_bytes(&context.input_bytes("camera")?, "camera")?;
        let data: Correspondences = context.input_json("correspondences").map_err(|e| {
            e.with_hint(r#"write {"points_base_m": [[x, y, z], …], "pixels": [[u, v], …]}"#)
        })?;
        if let Some(i) = (data.points_base_m.iter().flatten())
            .chain(data.pixels.iter().flatten())
            .position(|v| !v.is_finite())
        {
            return Err(OpError::new(format!(
                "input `correspondences` holds a non-finite number (value {i} in reading order)"
            )));
        }
        let points: Vec<Point3<f64>> = data
            .points_base_m
            .iter()
            .map(|p| Point3::from(*p))
            .collect();
        let result = calibrate(&initial, &points, &data.pixels, params)?;
        context.log(format!(
            "{} points, RMSE {:.3} px (DLT {:.3} px), {} iterations",
            points.len(),
            result.rmse_px,
            result.initial_rmse_px,
            result.iterations
        ));
        context.put_output_bytes("camera", result.camera.to_toml_string().as_bytes())?;
        context.put_output_json(
            "report",
            &serde_json::json!({
                "points": points.len(),
                "rmse_px": result.rmse_px,
                "initial_rmse_px": result.initial_rmse_px,
                "iterations": result.iterations,
                "residuals_px": result.residuals_px,
                "parameter_std": result.parameter_std,
            }),
        )?;
        Ok(())
    }
}
