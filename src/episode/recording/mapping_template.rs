//! A reader mapping skeleton for a recording (`gra-repro episode mapping-template BAG`): every
//! role filled with the present topic of its message type that its name makes likeliest (the
//! colour stream, not depth; the camera_info beside the image; `/joint_states`; a gripper's
//! joint states), the other candidates in a comment, the roles the reader derives left out
//! with a word on how. The text parses as a mapping once each required role has a topic.

use super::gather::topic_types;
use super::mapping::Role;
use super::mcap_reader::recording_parts;
use crate::episode::error::EpisodeError;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// How likely `topic` plays `role` by its name (higher is likelier; below 0: never chosen for
/// an optional role). `image` is the chosen image topic, for the camera_info beside it.
fn score(role: Role, topic: &str, image: Option<&str>) -> i32 {
    let has = |word: &str| topic.contains(word);
    let mut s = 0;
    match role {
        Role::Image => {
            s += 3 * i32::from(has("color") || has("rgb"));
            s += 2 * i32::from(has("image_raw") || has("image_rect"));
            s -= 6 * i32::from(has("depth") || has("infra") || has("/ir"));
        }
        Role::CameraInfo => {
            let parent = image.and_then(|i| i.rsplit_once('/')).map(|(p, _)| p);
            s += 10 * i32::from(parent.is_some_and(|p| topic == format!("{p}/camera_info")));
            s += 3 * i32::from(has("color") || has("rgb"));
            s -= 6 * i32::from(has("depth") || has("infra"));
        }
        Role::JointStates => {
            s += 10 * i32::from(topic == "/joint_states");
            s -= 5 * i32::from(has("gripper") || has("hand"));
        }
        Role::Gripper => {
            s += 5 * i32::from(has("gripper") || has("finger") || has("width") || has("hand"));
            s -= 10 * i32::from(topic == "/joint_states");
            s -= 1;
        }
        Role::EePose => {
            s += 5 * i32::from(has("ee") || has("tcp") || has("end_effector"));
            s -= 1;
        }
        Role::Action => s += 5 * i32::from(has("action") || has("command")) - 1,
        Role::Instruction => s += 5 * i32::from(has("instruction") || has("language")) - 1,
    }
    s
}

/// The present topics that may play `role`, likeliest first (ties by name).
fn candidates(types: &BTreeMap<String, String>, role: Role, image: Option<&str>) -> Vec<String> {
    let mut found: Vec<(i32, String)> = (types.iter())
        .filter(|(_, ty)| role.types().iter().any(|t| t.schema_name() == ty.as_str()))
        .map(|(topic, _)| (score(role, topic, image), topic.clone()))
        .collect();
    found.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| a.1.cmp(&b.1)));
    let optional = !matches!(role, Role::Image | Role::CameraInfo | Role::JointStates);
    found
        .into_iter()
        .filter(|(s, _)| !optional || *s >= 0)
        .map(|(_, topic)| topic)
        .collect()
}

/// What the reader does when an optional role is left out.
fn derived(role: Role) -> &'static str {
    match role {
        Role::EePose => "FK of the arm joints with the recipe's URDF",
        Role::Gripper => "the finger joints of `joint_states`",
        Role::Action => "the moves between consecutive EE poses",
        Role::Instruction => "the [episode] instruction below, or the node's",
        _ => "",
    }
}

/// The mapping skeleton for the recording at `path` (an MCAP file or a rosbag2 folder).
pub fn mapping_template(path: &Path) -> Result<String, EpisodeError> {
    let types = topic_types(&recording_parts(path)?)?;
    Ok(template_text(path, &types))
}

/// The skeleton for a recording with these topics (topic → schema name).
pub fn template_text(path: &Path, types: &BTreeMap<String, String>) -> String {
    let mut out = String::new();
    let shown = path.display();
    writeln!(
        out,
        "# Reader mapping for {shown}, filled by `gra-repro episode mapping-template` from its\n\
         # topics. Check it with `gra-repro episode check {shown} --mapping FILE`, then give\n\
         # it to `data.real_dataset` as its `mapping` input (docs/formats.md §1, \"Reading\",\n\
         # has every key). Roles left out are derived.\n\n[topics]"
    )
    .ok();
    let mut image = None;
    for role in Role::ALL {
        let found = candidates(types, role, image.as_deref());
        let others = if found.len() > 1 {
            format!("  # also of that type: {}", found[1..].join(", "))
        } else {
            String::new()
        };
        match (found.first(), derived(role)) {
            (Some(topic), _) => {
                writeln!(out, "{} = \"{topic}\"{others}", role.key()).ok();
                if role == Role::Image {
                    image = Some(topic.clone());
                }
            }
            (None, "") => {
                writeln!(
                    out,
                    "{} = \"\"  # no {} topic is recorded: record one",
                    role.key(),
                    role.type_names().replace('`', "")
                )
                .ok();
            }
            (None, how) => {
                writeln!(out, "# {}: none recorded, derived from {how}", role.key()).ok();
            }
        }
    }
    let tf: Vec<&str> = ["/tf_static", "/tf"]
        .into_iter()
        .filter(|t| types.contains_key(*t))
        .collect();
    let tf_list: Vec<String> = tf.iter().map(|t| format!("\"{t}\"")).collect();
    writeln!(out, "tf = [{}]", tf_list.join(", ")).ok();
    out.push_str(
        "\n[frames]\n\
         # base = \"fr3_link0\"     # default: the URDF's root link when TF reaches the camera\n\
         # camera = \"camera_color_optical_frame\"  # default: the first image's frame_id\n\
         \n[joints]\n\
         # arm = [\"fr3_joint1\", …]  # default: the URDF chain's joints, by name\n\
         # fingers = [\"fr3_finger_joint1\", \"fr3_finger_joint2\"]  # default: the URDF's\n\
         \n[episode]\n\
         # task = \"cube_pad\"\n\
         # instruction = \"put the cube on the pad\"  # unless the bag, the node or\n\
         #                                           # `episode check --instruction` has one\n\
         success = true\n",
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::recording::mapping::EpisodeMapping;

    #[test]
    fn a_realsense_franka_bag_gets_its_colour_stream_and_gripper() {
        let types: BTreeMap<String, String> = [
            ("/camera/camera/color/image_raw", "sensor_msgs/msg/Image"),
            (
                "/camera/camera/color/camera_info",
                "sensor_msgs/msg/CameraInfo",
            ),
            (
                "/camera/camera/depth/image_rect_raw",
                "sensor_msgs/msg/Image",
            ),
            (
                "/camera/camera/depth/camera_info",
                "sensor_msgs/msg/CameraInfo",
            ),
            ("/joint_states", "sensor_msgs/msg/JointState"),
            ("/fr3_gripper/joint_states", "sensor_msgs/msg/JointState"),
            ("/tf_static", "tf2_msgs/msg/TFMessage"),
            ("/diagnostics", "std_msgs/msg/String"),
        ]
        .into_iter()
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect();
        let text = template_text(Path::new("bag"), &types);
        let mapping = EpisodeMapping::from_toml(&text, Path::new("t.toml")).unwrap();
        let t = &mapping.topics;
        assert_eq!(t.image, "/camera/camera/color/image_raw");
        assert_eq!(t.camera_info, "/camera/camera/color/camera_info");
        assert_eq!(t.joint_states, "/joint_states");
        assert_eq!(t.gripper.as_deref(), Some("/fr3_gripper/joint_states"));
        assert_eq!((t.ee_pose.as_deref(), t.action.as_deref()), (None, None));
        // `/diagnostics` is a String but not an instruction by its name.
        assert_eq!(t.instruction, None);
        assert_eq!(t.tf, vec!["/tf_static".to_string()]);
        assert!(text.contains("# also of that type: /camera/camera/depth/image_rect_raw"));
    }

    #[test]
    fn a_missing_required_role_is_named() {
        let types = BTreeMap::from([(
            "/joint_states".to_string(),
            "sensor_msgs/msg/JointState".to_string(),
        )]);
        let text = template_text(Path::new("bag"), &types);
        assert!(
            text.contains("image = \"\"  # no sensor_msgs/msg/CompressedImage"),
            "{text}"
        );
        // Parsing names the empty role.
        let error = EpisodeMapping::from_toml(&text, Path::new("t.toml")).unwrap_err();
        assert!(error.contains("`[topics] image` is empty"), "{error}");
    }
}
