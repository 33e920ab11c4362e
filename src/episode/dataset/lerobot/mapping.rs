//! Which features of a LeRobot dataset play which role, for datasets gra-repro did not write
//! (no `meta/gra_repro.toml`): the frames, the vector holding the arm joints and the gripper,
//! and optionally the EE pose and the actions. What a dataset lacks is derived as the MCAP
//! reader derives it: the EE pose by FK of the joints with the recipe's URDF, the actions as the
//! paper's Δa of consecutive EE poses with the gripper command from the width.

use super::{ACTION, EE_POSE, STATE};

/// The feature mapping of a foreign LeRobot dataset (`data.lerobot_dataset`'s `features`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FeatureMapping {
    /// The camera frames, e.g. `observation.images.front`: an `image` feature (PNG or JPEG
    /// embedded in the Parquet files) or a `video` one (MP4 files under `videos/`, decoded by
    /// the `ffmpeg` program).
    pub image: String,
    /// The vector feature that holds the arm joints (radians, in the URDF chain's order) and
    /// the gripper (default `observation.state`).
    #[serde(default = "default_state")]
    pub state: String,
    /// How many leading values of `state` are the arm joints (default: the joints of the URDF
    /// chain of input `robot`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joints: Option<usize>,
    /// Where the gripper opening is and how it converts to metres.
    #[serde(default)]
    pub gripper: GripperMapping,
    /// A 7-value EE pose feature `[x, y, z, qx, qy, qz, qw]` (metres, in the robot's base frame);
    /// default: FK of the joints with input `robot`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ee_pose: Option<String>,
    /// A 7-value action feature holding the paper's Δa (translation in metres and axis-angle
    /// rotation of the EE in the base frame, then the gripper command, 1 open); default: Δa of
    /// consecutive EE poses. A dataset's joint-velocity or absolute-pose actions are not Δa:
    /// leave this out for them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action: Option<String>,
    /// Derived gripper command: open (1) when the width reaches this many metres (default 90 %
    /// of the episode's widest opening).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper_open_above_m: Option<f64>,
}

/// The gripper value of `state`: width in metres = `offset_m` + `scale_m` × value.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GripperMapping {
    /// Index in `state` (default: the value right after the arm joints).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index: Option<usize>,
    /// Metres per unit of the value (default 1: the value is the width in metres). A value in
    /// [0, 1] with 1 closed, on a gripper opening 8 cm: `scale_m = -0.08`, `offset_m = 0.08`.
    #[serde(default = "one")]
    pub scale_m: f64,
    /// The width at value 0, metres (default 0).
    #[serde(default)]
    pub offset_m: f64,
}

impl Default for GripperMapping {
    fn default() -> Self {
        Self {
            index: None,
            scale_m: 1.0,
            offset_m: 0.0,
        }
    }
}

fn default_state() -> String {
    STATE.to_string()
}

fn one() -> f64 {
    1.0
}

impl FeatureMapping {
    /// The layout gra-repro writes: `observation.images.<camera>`, `observation.state` = the
    /// joints then the width in metres, `observation.ee_pose` and `action` as recorded.
    pub fn gra_layout(camera: &str, state_width: usize) -> Self {
        let joints = state_width.saturating_sub(1);
        Self {
            image: super::image_feature(camera),
            state: STATE.to_string(),
            joints: Some(joints),
            gripper: GripperMapping {
                index: Some(joints),
                ..GripperMapping::default()
            },
            ee_pose: Some(EE_POSE.to_string()),
            action: Some(ACTION.to_string()),
            gripper_open_above_m: None,
        }
    }

    /// The width in metres of a state vector's gripper value.
    pub fn width_m(&self, value: f64) -> f64 {
        let GripperMapping {
            scale_m, offset_m, ..
        } = self.gripper;
        // The identity leaves the value's bits alone (0 + -0.0 would be +0.0).
        if scale_m == 1.0 && offset_m == 0.0 {
            value
        } else {
            offset_m + scale_m * value
        }
    }
}
