//! The MCAP episode layout (docs/formats.md, "MCAP episode layout"): topic names, their ROS 2
//! message types, frame names, attachment and metadata names. Writer, reader and `check` all
//! take the layout from here, so the three cannot drift apart.

use super::ros2_messages::Ros2Type;

/// Version of the layout, stored in the episode metadata record.
pub const LAYOUT_VERSION: &str = "gra-episode/1";
/// MCAP header profile: the messages are ROS 2 (`ros2msg` schemas, CDR messages).
pub const PROFILE: &str = "ros2";
/// Schema encoding and message encoding of every layout topic.
pub const SCHEMA_ENCODING: &str = "ros2msg";
pub const MESSAGE_ENCODING: &str = "cdr";

/// Camera name used when a caller does not choose one.
pub const DEFAULT_CAMERA: &str = "third_person";

pub const TOPIC_TF_STATIC: &str = "/tf_static";
/// Link transforms per step (`tf2_msgs/msg/TFMessage`), from the joint states by FK.
pub const TOPIC_TF: &str = "/tf";
/// The URDF text (`std_msgs/msg/String`), once at the start, latched.
pub const TOPIC_ROBOT_DESCRIPTION: &str = "/robot_description";
pub const TOPIC_JOINT_STATES: &str = "/robot/joint_states";
pub const TOPIC_EE_POSE: &str = "/robot/ee_pose";
pub const TOPIC_GRIPPER_WIDTH: &str = "/robot/gripper_width";
pub const TOPIC_ACTION: &str = "/robot/action";
pub const TOPIC_INSTRUCTION: &str = "/instruction";

/// The robot base frame of an episode without a usable URDF (and of layout version 1 files
/// before the URDF's root link was used): EE poses and camera extrinsics are expressed in it.
/// With a URDF the base frame is its root link (`fr3_link0`).
pub const BASE_FRAME: &str = "base";

/// The `offered_qos_profiles` channel metadata of a latched topic (`/robot_description`,
/// `/tf_static`): history keep_last (1), depth 1, reliability reliable (1), durability
/// transient_local (1), liveliness automatic (1), infinite durations, in the YAML form rosbag2
/// writes (its key order; policies as numbers, the form Humble's rosbag2 reads and the form
/// Jazzy's reads from an MCAP file, whose metadata version is 2; rosbags reads both).
pub const LATCHED_QOS_PROFILES: &str = "- history: 1
  depth: 1
  reliability: 1
  durability: 1
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 9223372036
    nsec: 854775807
  liveliness: 1
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false";

/// The channel metadata key rosbag2 keeps QoS profiles under.
pub const QOS_METADATA_KEY: &str = "offered_qos_profiles";

/// Whether a topic is latched (transient local): its channel carries
/// [`LATCHED_QOS_PROFILES`], so `ros2 bag play` republishes it to late subscribers.
pub fn is_latched(topic: &str) -> bool {
    topic == TOPIC_TF_STATIC || topic == TOPIC_ROBOT_DESCRIPTION
}

/// Attachment names and media types.
pub const URDF_ATTACHMENT: &str = "robot.urdf";
pub const URDF_MEDIA_TYPE: &str = "application/xml";
pub const CALIBRATION_ATTACHMENT: &str = "calibration.toml";
pub const CALIBRATION_MEDIA_TYPE: &str = "application/toml";

/// Name of the metadata record that holds [`crate::episode::EpisodeMeta`].
pub const METADATA_NAME: &str = "episode";

/// Label of the one dimension of the action array, naming its components in order.
pub const ACTION_LABEL: &str = "dx_m,dy_m,dz_m,roll_rad,pitch_rad,yaw_rad,gripper";

/// `/camera/<name>/image/compressed` (`sensor_msgs/msg/CompressedImage`, PNG or JPEG).
pub fn image_topic(camera: &str) -> String {
    format!("/camera/{camera}/image/compressed")
}

/// `/camera/<name>/camera_info` (`sensor_msgs/msg/CameraInfo`).
pub fn camera_info_topic(camera: &str) -> String {
    format!("/camera/{camera}/camera_info")
}

/// The optical frame of a camera (OpenCV convention), the `frame_id` of its images and the
/// child frame of its `/tf_static` transform.
pub fn camera_frame(camera: &str) -> String {
    format!("{camera}_optical_frame")
}

/// The camera name of an image topic, if it follows the layout.
pub fn camera_of_image_topic(topic: &str) -> Option<&str> {
    topic
        .strip_prefix("/camera/")?
        .strip_suffix("/image/compressed")
        .filter(|name| !name.is_empty() && !name.contains('/'))
}

/// Every topic an episode recorded with `camera` must carry, with its message type.
pub fn required_topics(camera: &str) -> Vec<(String, Ros2Type)> {
    vec![
        (image_topic(camera), Ros2Type::CompressedImage),
        (camera_info_topic(camera), Ros2Type::CameraInfo),
        (TOPIC_TF_STATIC.to_string(), Ros2Type::TfMessage),
        (TOPIC_JOINT_STATES.to_string(), Ros2Type::JointState),
        (TOPIC_EE_POSE.to_string(), Ros2Type::PoseStamped),
        (TOPIC_GRIPPER_WIDTH.to_string(), Ros2Type::Float64),
        (TOPIC_ACTION.to_string(), Ros2Type::Float64MultiArray),
        (TOPIC_INSTRUCTION.to_string(), Ros2Type::String),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_names_round_trip_through_topics() {
        assert_eq!(camera_of_image_topic(&image_topic("wrist")), Some("wrist"));
        assert_eq!(camera_of_image_topic("/camera//image/compressed"), None);
        assert_eq!(camera_of_image_topic("/robot/ee_pose"), None);
    }
}
