//! The reader mapping: which topic of a recording plays which role of an episode (image,
//! camera_info, joint_states, and the optional ee_pose, gripper, action, instruction), which
//! TF topics and frames place the camera, which joints are the arm's and the fingers', and the
//! episode facts a bag without an `episode` metadata record lacks. One TOML table serves
//! `data.real_dataset` (input `mapping`) and `gra-repro episode check --mapping`; the same
//! value, so the two read a recording the same way (docs/formats.md §1, "Reading").
//!
//! A role left out of a mapping file is *none*: the reader derives it (EE pose by FK of the arm
//! joints, gripper width from the finger joints, actions from consecutive EE poses). Without a
//! file the reader uses [`EpisodeMapping::gra_layout`], the layout gra-repro writes, so its own
//! episodes read exactly as before.

use super::layout;
use super::ros2_messages::Ros2Type;
use std::path::Path;

/// The roles of a recording's topics, in the order problems are listed.
#[derive(Clone, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopicMapping {
    /// `sensor_msgs/msg/Image` (rgb8, bgr8, mono8) or `sensor_msgs/msg/CompressedImage`
    /// (PNG, JPEG).
    pub image: String,
    /// `sensor_msgs/msg/CameraInfo` of that camera.
    pub camera_info: String,
    /// `sensor_msgs/msg/JointState` with the arm joints (by name; other joints are ignored).
    pub joint_states: String,
    /// `geometry_msgs/msg/PoseStamped` TCP pose in the base frame; none = FK of the joints.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ee_pose: Option<String>,
    /// `std_msgs/msg/Float64` finger distance (m), or a `sensor_msgs/msg/JointState` of the
    /// finger joints (width = their sum); none = the finger joints of `joint_states`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper: Option<String>,
    /// `std_msgs/msg/Float64MultiArray` `[dx dy dz roll pitch yaw gripper]`; none = derived
    /// from consecutive EE poses and the gripper width.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action: Option<String>,
    /// `std_msgs/msg/String`; none = the metadata record's or the mapping's instruction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instruction: Option<String>,
    /// `tf2_msgs/msg/TFMessage` topics, composed into the chain base → camera (static first).
    #[serde(default = "default_tf_topics")]
    pub tf: Vec<String>,
    /// Per role key, topics tried in order when the role's own topic is not in the recording
    /// (one mapping for rigs that differ, e.g. the fingers on the gripper's topic or merged
    /// into `/joint_states`). The first present one plays the role.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub fallbacks: std::collections::BTreeMap<String, Vec<String>>,
}

fn default_tf_topics() -> Vec<String> {
    vec!["/tf_static".into(), "/tf".into()]
}

/// Frame names.
#[derive(Clone, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameMapping {
    /// The robot base frame; default: the URDF's root link when a TF chain from it reaches the
    /// camera, else `base`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base: Option<String>,
    /// The camera's optical frame (OpenCV: x right, y down, z forward); default: the
    /// `frame_id` of the first image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<String>,
}

/// Joint names.
#[derive(Clone, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointMapping {
    /// The arm joints in chain order; default: the URDF chain's joints to `tip_link`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arm: Option<Vec<String>>,
    /// Finger joints whose positions sum to the gripper width (Franka: each finger moves
    /// half the opening).
    #[serde(default)]
    pub fingers: Vec<String>,
    /// The TCP link for FK; default: the URDF's (`Robot::default_tip_link`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip_link: Option<String>,
}

/// What an episode is about when the bag has no `episode` metadata record.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeFallback {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instruction: Option<String>,
    /// Default true: a user's demonstrations are successes unless the bag says otherwise.
    #[serde(default = "yes")]
    pub success: bool,
}

fn yes() -> bool {
    true
}

impl Default for EpisodeFallback {
    fn default() -> Self {
        Self {
            task: None,
            instruction: None,
            success: true,
        }
    }
}

/// How derived values are made.
#[derive(Clone, Debug, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeriveMapping {
    /// A derived gripper command is 1 (open) where the next step's width is at least this,
    /// 0 (closed) below; default: 90 % of the episode's largest width (so a grasp on an object
    /// narrower than that reads as closed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper_open_above_m: Option<f64>,
}

/// How far the recorded calibration may lie from the recipe's camera. Intrinsics are compared
/// after scaling the recording to the recipe camera's resolution.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationTolerance {
    /// fx and fy, relative (default 0.02 = 2 %).
    pub focal_relative: f64,
    /// cx, cy, as a fraction of the width and height (default 0.02).
    pub principal_point_relative: f64,
    /// Each distortion coefficient, absolute (default 0.05).
    pub distortion: f64,
    /// Camera position, metres (default 0.02).
    pub translation_m: f64,
    /// Camera orientation, radians (default 0.035, about 2°).
    pub rotation_rad: f64,
}

impl Default for CalibrationTolerance {
    fn default() -> Self {
        Self {
            focal_relative: 0.02,
            principal_point_relative: 0.02,
            distortion: 0.05,
            translation_m: 0.02,
            rotation_rad: 0.035,
        }
    }
}

/// The whole mapping (the TOML file's tables).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeMapping {
    pub topics: TopicMapping,
    #[serde(default)]
    pub frames: FrameMapping,
    #[serde(default)]
    pub joints: JointMapping,
    #[serde(default)]
    pub episode: EpisodeFallback,
    #[serde(default)]
    pub derive: DeriveMapping,
    #[serde(default)]
    pub tolerance: CalibrationTolerance,
}

/// A role of the mapping: its key, the message types it accepts, and whether it may be none.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Image,
    CameraInfo,
    JointStates,
    EePose,
    Gripper,
    Action,
    Instruction,
}

impl Role {
    /// Every role, in listing order.
    pub const ALL: [Role; 7] = [
        Role::Image,
        Role::CameraInfo,
        Role::JointStates,
        Role::EePose,
        Role::Gripper,
        Role::Action,
        Role::Instruction,
    ];

    /// The mapping key (`[topics] <key> = "…"`).
    pub fn key(self) -> &'static str {
        match self {
            Role::Image => "image",
            Role::CameraInfo => "camera_info",
            Role::JointStates => "joint_states",
            Role::EePose => "ee_pose",
            Role::Gripper => "gripper",
            Role::Action => "action",
            Role::Instruction => "instruction",
        }
    }

    /// The message types a topic of this role may carry.
    pub fn types(self) -> &'static [Ros2Type] {
        match self {
            Role::Image => &[Ros2Type::CompressedImage, Ros2Type::Image],
            Role::CameraInfo => &[Ros2Type::CameraInfo],
            Role::JointStates => &[Ros2Type::JointState],
            Role::EePose => &[Ros2Type::PoseStamped],
            Role::Gripper => &[Ros2Type::Float64, Ros2Type::JointState],
            Role::Action => &[Ros2Type::Float64MultiArray],
            Role::Instruction => &[Ros2Type::String],
        }
    }

    /// The accepted schema names, for messages.
    pub fn type_names(self) -> String {
        self.types()
            .iter()
            .map(|t| format!("`{}`", t.schema_name()))
            .collect::<Vec<_>>()
            .join(" or ")
    }
}

impl EpisodeMapping {
    /// The layout gra-repro writes (docs/formats.md §1) for camera `camera`: every role
    /// present, arm joints from the URDF (or the first positions of a legacy `joint1…` list),
    /// finger joints `*_finger_joint1/2` when present, no fallbacks.
    pub fn gra_layout(camera: &str) -> Self {
        Self {
            topics: TopicMapping {
                image: layout::image_topic(camera),
                camera_info: layout::camera_info_topic(camera),
                joint_states: layout::TOPIC_JOINT_STATES.into(),
                ee_pose: Some(layout::TOPIC_EE_POSE.into()),
                gripper: Some(layout::TOPIC_GRIPPER_WIDTH.into()),
                action: Some(layout::TOPIC_ACTION.into()),
                instruction: Some(layout::TOPIC_INSTRUCTION.into()),
                tf: vec![layout::TOPIC_TF_STATIC.into(), "/tf".into()],
                fallbacks: Default::default(),
            },
            frames: FrameMapping {
                base: None,
                camera: Some(layout::camera_frame(camera)),
            },
            joints: JointMapping::default(),
            episode: EpisodeFallback {
                success: true,
                ..Default::default()
            },
            derive: DeriveMapping::default(),
            tolerance: CalibrationTolerance::default(),
        }
    }

    /// Parses a mapping file's text; `file` names it in the error.
    /// Errors name the file, line and column (`file:line:column: …`).
    pub fn from_toml(text: &str, file: &Path) -> Result<Self, String> {
        let mapping: Self = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((1, 1), |span| {
                crate::user_files::line_column(text, span.start)
            });
            format!(
                "{}:{line}:{column}: not a reader mapping: {}\n\nhint: see docs/formats.md §1 \
                 \"Reading\" or mappings/fr3_realsense_d435.toml",
                file.display(),
                e.message().trim_end()
            )
        })?;
        mapping.validate().map_err(|(keys, e)| {
            let (line, column) = crate::user_files::toml_place(text, &keys).unwrap_or((1, 1));
            format!("{}:{line}:{column}: {e}", file.display())
        })?;
        Ok(mapping)
    }

    /// The mapping for a recording whose topics are `present`: each role with fallbacks whose
    /// own topic is absent takes the first fallback present (none present: unchanged, so the
    /// missing topic is reported under its own name).
    pub fn resolve(&self, present: &std::collections::BTreeSet<String>) -> Self {
        let mut out = self.clone();
        for role in Role::ALL {
            let Some(fallbacks) = self.topics.fallbacks.get(role.key()) else {
                continue;
            };
            if self.topic(role).is_some_and(|t| present.contains(t)) {
                continue;
            }
            if let Some(found) = fallbacks.iter().find(|t| present.contains(t.as_str())) {
                let t = &mut out.topics;
                let found = found.clone();
                match role {
                    Role::Image => t.image = found,
                    Role::CameraInfo => t.camera_info = found,
                    Role::JointStates => t.joint_states = found,
                    Role::EePose => t.ee_pose = Some(found),
                    Role::Gripper => t.gripper = Some(found),
                    Role::Action => t.action = Some(found),
                    Role::Instruction => t.instruction = Some(found),
                }
            }
        }
        out
    }

    /// The first problem, with the keys of the value that has it.
    fn validate(&self) -> Result<(), (Vec<&'static str>, String)> {
        for key in self.topics.fallbacks.keys() {
            if !Role::ALL.iter().any(|r| r.key() == key) {
                return Err((
                    vec!["topics", "fallbacks"],
                    format!(
                        "`[topics.fallbacks] {key}` is not a role: the roles are {}",
                        Role::ALL.map(Role::key).join(", ")
                    ),
                ));
            }
        }
        for (key, topic) in [
            ("image", &self.topics.image),
            ("camera_info", &self.topics.camera_info),
            ("joint_states", &self.topics.joint_states),
        ] {
            if topic.is_empty() {
                return Err((
                    vec!["topics", key],
                    format!("`[topics] {key}` is empty: name the recording's topic"),
                ));
            }
        }
        if let Some(threshold) = self.derive.gripper_open_above_m
            && !(threshold.is_finite() && threshold > 0.0)
        {
            return Err((
                vec!["derive", "gripper_open_above_m"],
                format!(
                    "`[derive] gripper_open_above_m` = {threshold}: must be a positive width in \
                     metres"
                ),
            ));
        }
        let t = &self.tolerance;
        for (key, value) in [
            ("focal_relative", t.focal_relative),
            ("principal_point_relative", t.principal_point_relative),
            ("distortion", t.distortion),
            ("translation_m", t.translation_m),
            ("rotation_rad", t.rotation_rad),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err((
                    vec!["tolerance", key],
                    format!("`[tolerance] {key}` = {value}: must be a finite value ≥ 0"),
                ));
            }
        }
        Ok(())
    }

    /// The topic of `role`, `None` when the mapping leaves it to a fallback.
    pub fn topic(&self, role: Role) -> Option<&str> {
        let t = &self.topics;
        match role {
            Role::Image => Some(t.image.as_str()),
            Role::CameraInfo => Some(t.camera_info.as_str()),
            Role::JointStates => Some(t.joint_states.as_str()),
            Role::EePose => t.ee_pose.as_deref(),
            Role::Gripper => t.gripper.as_deref(),
            Role::Action => t.action.as_deref(),
            Role::Instruction => t.instruction.as_deref(),
        }
        .filter(|topic| !topic.is_empty())
    }

    /// Every role with a topic, in listing order.
    pub fn mapped_roles(&self) -> Vec<(Role, &str)> {
        Role::ALL
            .into_iter()
            .filter_map(|role| self.topic(role).map(|topic| (role, topic)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_mapping_parses_and_leaves_derived_roles_none() {
        let text = include_str!("../../../mappings/fr3_realsense_d435.toml");
        let mapping = EpisodeMapping::from_toml(text, Path::new("m.toml")).unwrap();
        assert_eq!(
            mapping.topic(Role::Image),
            Some("/camera/camera/color/image_raw")
        );
        assert_eq!(mapping.topic(Role::EePose), None);
        assert_eq!(mapping.topic(Role::Action), None);
        assert_eq!(mapping.frames.base.as_deref(), Some("fr3_link0"));
        assert!(mapping.episode.success);
    }

    #[test]
    fn a_misspelt_key_or_a_bad_threshold_is_refused_with_the_file() {
        let error = EpisodeMapping::from_toml(
            "[topics]\nimage = \"/i\"\ncamera_info = \"/c\"\njoint_states = \"/j\"\nee_poze = \"/p\"\n",
            Path::new("m.toml"),
        )
        .unwrap_err();
        assert!(
            error.contains("m.toml") && error.contains("ee_poze"),
            "{error}"
        );
        let error = EpisodeMapping::from_toml(
            "[topics]\nimage = \"/i\"\ncamera_info = \"/c\"\njoint_states = \"/j\"\n\
             [derive]\ngripper_open_above_m = -1.0\n",
            Path::new("m.toml"),
        )
        .unwrap_err();
        assert!(error.contains("gripper_open_above_m"), "{error}");
    }

    #[test]
    fn the_gra_layout_maps_every_role() {
        let mapping = EpisodeMapping::gra_layout("third_person");
        assert_eq!(mapping.mapped_roles().len(), 7);
        assert_eq!(
            mapping.topic(Role::Image),
            Some("/camera/third_person/image/compressed")
        );
    }
}
