//! The geometric path Φ for one hand track (paper §3.2): retarget the hand (camera frame) →
//! base frame through the camera's base_T_camera → warm-started IK on the twin → replay at the
//! frame clock with limits and collisions → FK → projection of the EE path into the image
//! (normalized image coordinates), from which `waypoints::waypoints_from_normalized` builds
//! the targets y^s for any horizon K.
//!
//! Frames where no hand survives gap filling hold the previous target (the first usable one
//! for leading frames) and are listed in the report. The frame clock is the track's (dt =
//! 1/fps): one replayed pose, and one waypoint target, per video frame. The per-episode report
//! lists every frame where IK did not converge (with residuals), where limits clamped, where a
//! collision blocked the step (and by what), and where the EE fell behind the camera.

use super::actions::{DeltaAction, delta_actions};
use super::error::GeometryError;
use super::replay::{BlockedFrame, ReplayParams, Twin};
use super::waypoints::{ImagePath, project_path};
use crate::camera::Camera;
use crate::hand::{GripperTarget, HandTrack, RetargetParams, retarget_track, to_base};
use crate::robot::{IkParams, IkSolver, Robot};
use nalgebra::Isometry3;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Settings of `derive_waypoints` (the `geometry.derive_waypoints` node's parameters).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DeriveParams {
    /// End-effector link; `None` = the robot's default tip (a `*tcp` link).
    pub tip_link: Option<String>,
    pub retarget: RetargetParams,
    pub ik: IkParams,
    pub replay: ReplayParams,
}

/// A frame where IK returned its best non-converged posture.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IkFailure {
    pub frame: usize,
    pub position_residual_m: f64,
    pub orientation_residual_rad: f64,
}

/// What happened on the way from hand to waypoints, frame by frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeriveReport {
    pub frames: usize,
    /// Frames without a usable hand after gap filling (their target was held).
    pub hand_missing: Vec<usize>,
    pub ik_not_converged: Vec<IkFailure>,
    pub position_clamped: Vec<usize>,
    pub velocity_clamped: Vec<usize>,
    pub blocked: Vec<BlockedFrame>,
    /// Frames whose replayed EE lies at or behind the camera (no image position).
    pub behind_camera: Vec<usize>,
}

/// The derived episode.
#[derive(Clone, Debug, PartialEq)]
pub struct DerivedEpisode {
    /// The replayed EE path in normalized image coordinates, one point per frame (`None` at or
    /// behind the camera): y^s is `waypoints_from_normalized(&ee_normalized, K)`.
    pub ee_normalized: ImagePath,
    /// Replayed end-effector poses (base frame), one per frame.
    pub ee_poses: Vec<Isometry3<f64>>,
    /// Replayed gripper opening per frame, metres.
    pub gripper_widths_m: Vec<f64>,
    /// Replayed arm joints per frame (chain order).
    pub joints: Vec<Vec<f64>>,
    pub report: DeriveReport,
}

impl DerivedEpisode {
    /// Delta actions of the replayed trajectory, gripper as opening / max width (1 open).
    pub fn actions(&self, max_width_m: f64) -> Vec<DeltaAction> {
        let gripper: Vec<f64> = self
            .gripper_widths_m
            .iter()
            .map(|w| (w / max_width_m).clamp(0.0, 1.0))
            .collect();
        delta_actions(&self.ee_poses, &gripper)
    }
}

/// Reusable deriver: the twin and IK solver are built once for many episodes.
#[derive(Clone, Debug)]
pub struct WaypointDeriver<'a> {
    twin: Twin<'a>,
    camera: Camera,
    params: DeriveParams,
    rest: Vec<f64>,
    /// Warm-start IK along the track (the default); off = every frame from the rest posture.
    pub warm_start: bool,
}

impl<'a> WaypointDeriver<'a> {
    pub fn new(
        robot: &'a Robot,
        camera: &Camera,
        params: DeriveParams,
    ) -> Result<WaypointDeriver<'a>, GeometryError> {
        let tip = params
            .tip_link
            .clone()
            .unwrap_or_else(|| robot.default_tip_link().to_string());
        let twin = Twin::new(robot, &tip)?;
        // Validates the IK parameters (rest posture length, finiteness) up front.
        IkSolver::new(&twin.chain, params.ik.clone())?;
        let rest = match &params.ik.rest_posture {
            Some(rest) => rest.clone(),
            None => twin.chain.mid_posture(),
        };
        Ok(WaypointDeriver {
            twin,
            camera: camera.clone(),
            params,
            rest,
            warm_start: true,
        })
    }

    pub fn derive(&self, track: &HandTrack) -> Result<DerivedEpisode, GeometryError> {
        let targets = to_base(&retarget_track(track, &self.params.retarget), &self.camera);
        let (targets, hand_missing) = hold_missing(&targets).ok_or(GeometryError::EmptyTrack {
            frames: track.frames.len(),
        })?;
        let mut solver = IkSolver::new(&self.twin.chain, self.params.ik.clone())?;
        let mut seed = self.rest.clone();
        let mut commanded = Vec::with_capacity(targets.len());
        let mut ik_not_converged = Vec::new();
        for (frame, target) in targets.iter().enumerate() {
            let result = solver.solve(&target.pose, &seed)?;
            if !result.converged {
                ik_not_converged.push(IkFailure {
                    frame,
                    position_residual_m: result.position_residual_m,
                    orientation_residual_rad: result.orientation_residual_rad,
                });
            }
            if self.warm_start {
                seed.clone_from(&result.joints);
            }
            commanded.push(result.joints);
        }
        let widths: Vec<f64> = targets.iter().map(|t| t.width_m).collect();
        let replay = self
            .twin
            .replay(&commanded, &widths, 1.0 / track.fps, &self.params.replay)?;
        let positions: Vec<_> = (replay.ee_poses.iter())
            .map(|pose| pose.translation.vector.into())
            .collect();
        let ee_normalized = project_path(&positions, &self.camera);
        let behind_camera = (0..ee_normalized.len())
            .filter(|&t| ee_normalized[t].is_none())
            .collect();
        Ok(DerivedEpisode {
            report: DeriveReport {
                frames: targets.len(),
                hand_missing,
                ik_not_converged,
                position_clamped: replay.position_clamped,
                velocity_clamped: replay.velocity_clamped,
                blocked: replay.blocked,
                behind_camera,
            },
            ee_normalized,
            ee_poses: replay.ee_poses,
            gripper_widths_m: replay.gripper_widths_m,
            joints: replay.arm_joints,
        })
    }
}

/// One-shot form of `WaypointDeriver::derive`.
pub fn derive_waypoints(
    track: &HandTrack,
    robot: &Robot,
    camera: &Camera,
    params: &DeriveParams,
) -> Result<DerivedEpisode, GeometryError> {
    WaypointDeriver::new(robot, camera, params.clone())?.derive(track)
}

/// Missing targets replaced by the previous one (leading ones by the first); the indices that
/// were missing. `None` when every frame is missing.
pub(crate) fn hold_missing(
    targets: &[Option<GripperTarget>],
) -> Option<(Vec<GripperTarget>, Vec<usize>)> {
    let first = targets.iter().flatten().next().copied()?;
    let mut held = first;
    let mut missing = Vec::new();
    let filled = targets
        .iter()
        .enumerate()
        .map(|(frame, target)| match target {
            Some(t) => {
                held = *t;
                *t
            }
            None => {
                missing.push(frame);
                held
            }
        })
        .collect();
    Some((filled, missing))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::camera::D435_THIRD_PERSON_TOML;
    use crate::geometry::waypoints::waypoints_from_normalized;
    use crate::hand::retarget::synthetic_hand_keypoints;
    use crate::hand::{HandFrame, Handedness};
    use crate::robot::{FR3_TCP_LINK, FR3_URDF, FRANKA_READY_POSE};
    use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};

    /// An 81-frame synthetic demonstration: the hand (gripper frame pointing down) moves from
    /// above a cube at (0.45, −0.1) down to it, closes, and carries it to (0.55, 0.15).
    pub(crate) fn synthetic_episode(camera: &Camera) -> (HandTrack, Vec<Isometry3<f64>>) {
        let down = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
        let waypoints = [
            (0, Vector3::new(0.45, -0.1, 0.30), 0.07),
            (25, Vector3::new(0.45, -0.1, 0.05), 0.07),
            (35, Vector3::new(0.45, -0.1, 0.05), 0.01),
            (60, Vector3::new(0.55, 0.15, 0.25), 0.01),
            (80, Vector3::new(0.55, 0.15, 0.08), 0.07),
        ];
        let mut frames = Vec::new();
        let mut poses = Vec::new();
        for t in 0..81 {
            let segment = waypoints.windows(2).find(|w| t <= w[1].0).unwrap();
            let (t0, p0, a0) = segment[0];
            let (t1, p1, a1) = segment[1];
            let s = (t - t0) as f64 / (t1 - t0) as f64;
            let pose_base = Isometry3::from_parts(Translation3::from(p0 + (p1 - p0) * s), down);
            let pose_camera = camera.base_T_camera.inverse() * pose_base;
            let local = synthetic_hand_keypoints(a0 + (a1 - a0) * s, Handedness::Right);
            let mut keypoints_m = [[0.0; 3]; 21];
            for (out, k) in keypoints_m.iter_mut().zip(&local) {
                *out = (pose_camera * Point3::from(*k)).coords.into();
            }
            frames.push(if t == 40 || t == 41 {
                None
            } else {
                Some(HandFrame {
                    keypoints_m,
                    confidence: 0.95,
                })
            });
            poses.push(pose_base);
        }
        (
            HandTrack {
                fps: 16.0,
                handedness: Handedness::Right,
                frames,
            },
            poses,
        )
    }

    pub(crate) fn franka_params() -> DeriveParams {
        DeriveParams {
            tip_link: Some(FR3_TCP_LINK.into()),
            ik: IkParams {
                rest_posture: Some(FRANKA_READY_POSE.to_vec()),
                ..IkParams::default()
            },
            ..DeriveParams::default()
        }
    }

    #[test]
    fn a_feasible_demonstration_replays_exactly_and_projects_to_its_waypoints() {
        let camera = Camera::from_toml_str(D435_THIRD_PERSON_TOML, "cam").unwrap();
        let robot = Robot::from_urdf_str(FR3_URDF).unwrap();
        let (track, truth) = synthetic_episode(&camera);
        let derived = derive_waypoints(&track, &robot, &camera, &franka_params()).unwrap();
        let report = &derived.report;
        assert_eq!(report.frames, 81);
        assert!(
            report.hand_missing.is_empty(),
            "the 2-frame gap is interpolated"
        );
        assert!(
            report.ik_not_converged.is_empty(),
            "{:?}",
            report.ik_not_converged
        );
        assert!(report.blocked.is_empty(), "{:?}", report.blocked);
        assert!(report.position_clamped.is_empty() && report.velocity_clamped.is_empty());
        for (reached, wanted) in derived.ee_poses.iter().zip(&truth) {
            assert!((reached.translation.vector - wanted.translation.vector).norm() < 1e-4);
            assert!(reached.rotation.angle_to(&wanted.rotation) < 1e-3);
        }
        // y^s of frame 0 is the projection of the true poses at frames 1..=8.
        let expected: Vec<f64> = (1..=8)
            .flat_map(|t| {
                camera
                    .project_normalized(&Point3::from(truth[t].translation.vector))
                    .coordinates()
                    .unwrap()
            })
            .collect();
        let waypoints = waypoints_from_normalized(&derived.ee_normalized, 8).unwrap();
        for (got, want) in waypoints.targets[0].iter().zip(&expected) {
            assert!((got - want).abs() < 1e-5 / 0.6, "{got} vs {want}");
        }
        assert!(
            (derived.gripper_widths_m[45] - 0.01).abs() < 1e-9
                && (derived.gripper_widths_m[0] - 0.07).abs() < 1e-9
        );
    }

    #[test]
    fn parameters_round_trip_refuse_unknown_fields_and_have_a_schema() {
        let params = franka_params();
        let json = serde_json::to_string(&params).unwrap();
        assert_eq!(serde_json::from_str::<DeriveParams>(&json).unwrap(), params);
        let defaults: DeriveParams = serde_json::from_str("{}").unwrap();
        assert_eq!(defaults, DeriveParams::default());
        assert!(
            serde_json::from_str::<DeriveParams>(r#"{"tip_link": null, "horizon": 8}"#).is_err()
        );
        let typo = serde_json::from_str::<DeriveParams>(r#"{"ik": {"restart": 3}}"#).unwrap_err();
        assert!(typo.to_string().contains("restart"), "{typo}");
        let schema = serde_json::to_string(&schemars::schema_for!(DeriveParams)).unwrap();
        assert!(schema.contains("collision_substeps") && schema.contains("tcp_offset_hand_m"));
    }

    #[test]
    fn obstacles_and_unreachable_targets_are_reported() {
        let camera = Camera::from_toml_str(D435_THIRD_PERSON_TOML, "cam").unwrap();
        let robot = Robot::from_urdf_str(FR3_URDF).unwrap();
        let (mut track, _) = synthetic_episode(&camera);
        // Frames 70..81 are pushed 3 m away: IK cannot reach them.
        for frame in track.frames[70..].iter_mut().flatten() {
            for k in &mut frame.keypoints_m {
                k[2] += 3.0;
            }
        }
        let mut params = franka_params();
        params.ik.restarts = 1;
        params.replay.scene_boxes.push(crate::robot::SceneBox {
            name: "wall".into(),
            centre_m: [0.5, 0.02, 0.2],
            rpy_rad: [0.0; 3],
            half_extents_m: [0.2, 0.01, 0.3],
        });
        let derived = derive_waypoints(&track, &robot, &camera, &params).unwrap();
        let report = &derived.report;
        assert!(
            report.ik_not_converged.iter().all(|f| f.frame >= 70)
                && report.ik_not_converged.len() == 11
        );
        assert!(
            report
                .ik_not_converged
                .iter()
                .all(|f| f.position_residual_m > 0.5)
        );
        let first_block = report.blocked.first().expect("the wall blocks the carry");
        assert!(
            first_block.frame > 35 && first_block.frame < 60,
            "{first_block:?}"
        );
        assert!(first_block.contacts.iter().any(
            |c| matches!(c, crate::robot::Contact::SceneBox { object, .. } if object == "wall")
        ));
        let empty = HandTrack {
            fps: 16.0,
            handedness: Handedness::Right,
            frames: vec![None; 4],
        };
        assert!(matches!(
            derive_waypoints(&empty, &robot, &camera, &params),
            Err(GeometryError::EmptyTrack { frames: 4 })
        ));
    }
}
