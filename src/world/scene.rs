//! Scene layout of the simulated tabletop: the documented workspace, seeded initial states
//! (object and target poses, a slightly perturbed start posture), and the default third-person
//! camera used until a calibration file is given.
//!
//! Frames: the robot base is the origin; the table top is the plane z = 0; x points away from
//! the robot, y to its left. Object and target poses are the centre of their footprint on the
//! table with a yaw about z. Metres and radians.

use super::error::{WorldError, check_range};
use super::task::Task;
use crate::camera::Camera;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Where objects and targets may be placed, and how far apart.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SceneParams {
    /// Workspace in the base frame, metres. Defaults x ∈ [0.35, 0.7], y ∈ [−0.25, 0.25]: in
    /// front of the FR3 and comfortably inside its reach with a top-down gripper.
    pub x_min_m: f64,
    pub x_max_m: f64,
    pub y_min_m: f64,
    pub y_max_m: f64,
    /// Minimum clearance between the object's and the target's footprints, default 0.04 m.
    pub min_gap_m: f64,
    /// Standard deviation of the start posture around the rest posture, radians, default 0.05.
    pub start_joint_noise_rad: f64,
    /// Where the target goes, when not anywhere in the workspace above (default: anywhere in
    /// it, as the object). Separate regions give narrow layouts, e.g. the object always on the
    /// right and the target on the left.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_region: Option<Region>,
    /// Largest |yaw| of the object and the target, radians (default π/4: every yaw of the
    /// square cube and pad).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub yaw_max_rad: Option<f64>,
}

/// A rectangle of the table in the base frame, metres.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Region {
    pub x_min_m: f64,
    pub x_max_m: f64,
    pub y_min_m: f64,
    pub y_max_m: f64,
}

impl Region {
    fn validate(&self, name: &str) -> Result<(), WorldError> {
        check_range(&format!("{name}.x_min_m"), self.x_min_m, 0.2, 0.85)?;
        check_range(&format!("{name}.x_max_m"), self.x_max_m, self.x_min_m, 0.85)?;
        check_range(&format!("{name}.y_min_m"), self.y_min_m, -0.6, 0.6)?;
        check_range(&format!("{name}.y_max_m"), self.y_max_m, self.y_min_m, 0.6)
    }
}

impl Default for SceneParams {
    fn default() -> Self {
        Self {
            x_min_m: 0.35,
            x_max_m: 0.7,
            y_min_m: -0.25,
            y_max_m: 0.25,
            min_gap_m: 0.04,
            start_joint_noise_rad: 0.05,
            target_region: None,
            yaw_max_rad: None,
        }
    }
}

/// The seeded start of one episode or trial.
#[derive(Clone, Debug, PartialEq)]
pub struct InitialState {
    pub task: Task,
    /// Object frame (footprint centre on the table, yaw about z), base frame.
    pub object_pose: Isometry3<f64>,
    /// Target frame (footprint centre on the table, yaw about z), base frame.
    pub target_pose: Isometry3<f64>,
    /// Start posture of the arm, radians.
    pub joint_positions_rad: Vec<f64>,
}

/// A pose on the table: position (x, y, 0) and a yaw about z.
pub fn table_pose(x_m: f64, y_m: f64, yaw_rad: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x_m, y_m, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad),
    )
}

impl SceneParams {
    pub fn validate(&self) -> Result<(), WorldError> {
        check_range("scene.x_min_m", self.x_min_m, 0.2, 0.85)?;
        check_range("scene.x_max_m", self.x_max_m, self.x_min_m, 0.85)?;
        check_range("scene.y_min_m", self.y_min_m, -0.6, 0.6)?;
        check_range("scene.y_max_m", self.y_max_m, self.y_min_m, 0.6)?;
        check_range("scene.min_gap_m", self.min_gap_m, 0.0, 0.5)?;
        if let Some(region) = &self.target_region {
            region.validate("scene.target_region")?;
        }
        if let Some(yaw) = self.yaw_max_rad {
            check_range("scene.yaw_max_rad", yaw, 0.0, std::f64::consts::PI)?;
        }
        check_range(
            "scene.start_joint_noise_rad",
            self.start_joint_noise_rad,
            0.0,
            0.3,
        )
    }

    /// Draws one initial state from `seed`: positions uniform in the workspace (the target's in
    /// its own region when one is given), yaws uniform in ±`yaw_max_rad`, and a start posture
    /// of rest + N(0, σ²) per joint (clamped to the limits). Rejection sampling keeps the
    /// footprints `min_gap_m` apart.
    pub fn sample(
        &self,
        task: Task,
        rest_posture_rad: &[f64],
        limits_rad: (&[f64], &[f64]),
        seed: u64,
    ) -> Result<InitialState, WorldError> {
        self.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let object = task.object();
        let target = task.target();
        let target_radius = if target.square {
            target.footprint_half_size_m * std::f64::consts::SQRT_2
        } else {
            target.footprint_half_size_m
        };
        let required = object.footprint_radius_m() + target_radius + self.min_gap_m;
        const TRIES: usize = 1000;
        for _ in 0..TRIES {
            let ox = rng.random_range(self.x_min_m..=self.x_max_m);
            let oy = rng.random_range(self.y_min_m..=self.y_max_m);
            let (tx, ty) = match &self.target_region {
                Some(r) => (
                    rng.random_range(r.x_min_m..=r.x_max_m),
                    rng.random_range(r.y_min_m..=r.y_max_m),
                ),
                None => (
                    rng.random_range(self.x_min_m..=self.x_max_m),
                    rng.random_range(self.y_min_m..=self.y_max_m),
                ),
            };
            // ±yaw_max as a fraction of the full span, so that the default (2·π/4 = π/2, an
            // exact scaling) draws bit for bit what it always drew.
            let yaw_span = 2.0 * self.yaw_max_rad.unwrap_or(std::f64::consts::FRAC_PI_4);
            let object_yaw = rng.random_range(-0.5..=0.5) * yaw_span;
            let target_yaw = rng.random_range(-0.5..=0.5) * yaw_span;
            if (ox - tx).hypot(oy - ty) < required {
                continue;
            }
            let noise = rand_distr::Normal::new(0.0, self.start_joint_noise_rad.max(1e-12))
                .expect("finite positive standard deviation");
            let joint_positions_rad = rest_posture_rad
                .iter()
                .enumerate()
                .map(|(i, &rest)| {
                    let value = rest + rng.sample(noise);
                    value.clamp(limits_rad.0[i], limits_rad.1[i])
                })
                .collect();
            return Ok(InitialState {
                task,
                object_pose: table_pose(ox, oy, object_yaw),
                target_pose: table_pose(tx, ty, target_yaw),
                joint_positions_rad,
            });
        }
        Err(WorldError::NoFreePlacement {
            task: task.id().to_string(),
            tries: TRIES,
        })
    }
}

/// The project's third-person D435 calibration (`cameras/d435_third_person.toml`, embedded as
/// `crate::camera::D435_THIRD_PERSON_TOML`): 640×480, f = 610 px, no distortion, front-right
/// of the robot. Any other calibration file works the same way through `Camera::load`.
pub fn default_camera() -> Result<Camera, WorldError> {
    Camera::from_toml_str(
        crate::camera::D435_THIRD_PERSON_TOML,
        "cameras/d435_third_person.toml",
    )
    .map_err(|error| WorldError::Camera {
        message: error.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::arm::{ArmKinematics, Fr3Arm, yaw_of};

    #[test]
    fn samples_stay_in_the_workspace_apart_and_are_reproducible() {
        let arm = Fr3Arm::default();
        let params = SceneParams::default();
        for task in Task::ALL {
            for seed in 0..50 {
                let a = params
                    .sample(task, arm.rest_posture_rad(), arm.joint_limits_rad(), seed)
                    .unwrap();
                let b = params
                    .sample(task, arm.rest_posture_rad(), arm.joint_limits_rad(), seed)
                    .unwrap();
                assert_eq!(a, b);
                for pose in [a.object_pose, a.target_pose] {
                    let p = pose.translation.vector;
                    assert!(p.x >= 0.35 && p.x <= 0.7 && p.y.abs() <= 0.25 && p.z == 0.0);
                }
                let gap =
                    (a.object_pose.translation.vector - a.target_pose.translation.vector).norm();
                assert!(
                    gap > task.object().footprint_radius_m() + task.target().footprint_half_size_m
                );
            }
        }
    }

    #[test]
    fn narrow_layouts_keep_the_object_and_the_target_in_their_regions() {
        let arm = Fr3Arm::default();
        let params = SceneParams {
            x_min_m: 0.5,
            x_max_m: 0.56,
            y_min_m: -0.15,
            y_max_m: -0.09,
            target_region: Some(Region {
                x_min_m: 0.5,
                x_max_m: 0.56,
                y_min_m: 0.09,
                y_max_m: 0.15,
            }),
            yaw_max_rad: Some(0.2),
            ..SceneParams::default()
        };
        for task in Task::ALL {
            for seed in 0..50 {
                let s = params
                    .sample(task, arm.rest_posture_rad(), arm.joint_limits_rad(), seed)
                    .unwrap();
                let (o, t) = (
                    s.object_pose.translation.vector,
                    s.target_pose.translation.vector,
                );
                assert!((0.5..=0.56).contains(&o.x) && (-0.15..=-0.09).contains(&o.y));
                assert!((0.5..=0.56).contains(&t.x) && (0.09..=0.15).contains(&t.y));
                assert!(yaw_of(&s.object_pose).abs() <= 0.2 + 1e-12);
                assert!(yaw_of(&s.target_pose).abs() <= 0.2 + 1e-12);
            }
        }
        let inverted = SceneParams {
            target_region: Some(Region {
                x_min_m: 0.6,
                x_max_m: 0.5,
                y_min_m: 0.0,
                y_max_m: 0.1,
            }),
            ..SceneParams::default()
        };
        let error = inverted.validate().unwrap_err().to_string();
        assert!(error.contains("scene.target_region.x_max_m"), "{error}");
    }

    #[test]
    fn default_camera_sees_every_workspace_corner() {
        let camera = default_camera().unwrap();
        for x in [0.35, 0.7] {
            for y in [-0.25, 0.25] {
                let p = camera
                    .project_pixel(&nalgebra::Point3::new(x, y, 0.0))
                    .coordinates()
                    .unwrap();
                assert!(
                    p[0] > 0.0 && p[0] < 639.0 && p[1] > 0.0 && p[1] < 479.0,
                    "{x} {y}: {p:?}"
                );
            }
        }
    }

    #[test]
    fn a_workspace_too_small_for_the_plate_is_an_error() {
        let arm = Fr3Arm::default();
        let params = SceneParams {
            x_max_m: 0.36,
            y_min_m: -0.01,
            y_max_m: 0.01,
            ..SceneParams::default()
        };
        let error = params
            .sample(
                Task::MangoPlate,
                arm.rest_posture_rad(),
                arm.joint_limits_rad(),
                1,
            )
            .unwrap_err();
        assert!(error.to_string().contains("mango_plate"), "{error}");
    }
}
