//! Tests of the viewer topics of a whole episode written with the FR3's URDF: joint names,
//! finger joints, `/robot_description` with its QoS, the base frame and the link transforms.

use super::*;
use crate::episode::recording::mcap_reader::{ReadOptions, read_episode_bytes};
use crate::episode::synthetic::{SyntheticSpec, synthetic_episode};
use crate::robot::{FR3_URDF, Robot};

fn fr3_episode() -> Episode {
    let mut episode = synthetic_episode(&SyntheticSpec::default());
    episode.urdf = Some(FR3_URDF.to_string());
    episode
}

/// One message: topic, channel metadata, log time, data.
type Message = (String, BTreeMap<String, String>, u64, Vec<u8>);

/// Every message of a file.
fn messages(bytes: &[u8]) -> Vec<Message> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            let channel = &m.channel;
            (
                channel.topic.clone(),
                channel.metadata.clone(),
                m.log_time,
                m.data.to_vec(),
            )
        })
        .collect()
}

#[test]
fn an_fr3_episode_carries_what_robot_state_publisher_needs() {
    let episode = fr3_episode();
    let bytes = episode_to_mcap_bytes(&episode, DEFAULT_CAMERA, &WriterOptions::default()).unwrap();
    let all = messages(&bytes);
    let on = |topic: &'static str| all.iter().filter(move |m| m.0 == topic);

    let descriptions: Vec<_> = on(TOPIC_ROBOT_DESCRIPTION).collect();
    assert_eq!(descriptions.len(), 1);
    assert_eq!(decode_string(&descriptions[0].3).unwrap(), FR3_URDF);
    assert_eq!(descriptions[0].2, WriterOptions::default().start_time_ns);
    for topic in [TOPIC_ROBOT_DESCRIPTION, TOPIC_TF_STATIC] {
        let metadata = &on(topic).next().unwrap().1;
        assert_eq!(metadata[QOS_METADATA_KEY], LATCHED_QOS_PROFILES, "{topic}");
    }
    assert!(
        on(TOPIC_TF).next().unwrap().1.is_empty(),
        "/tf is not latched"
    );

    let joints = JointState::decode(&on(TOPIC_JOINT_STATES).next().unwrap().3).unwrap();
    let mut names: Vec<String> = (1..=7).map(|i| format!("fr3_joint{i}")).collect();
    names.extend(["fr3_finger_joint1".into(), "fr3_finger_joint2".into()]);
    assert_eq!(joints.name, names);
    let step = &episode.steps[0];
    assert_eq!(&joints.position[..7], step.joint_positions_rad.as_slice());
    let half = step.gripper_width_m / 2.0;
    assert_eq!(&joints.position[7..], &[half, half]);

    let pose = PoseStamped::decode(&on(TOPIC_EE_POSE).next().unwrap().3).unwrap();
    assert_eq!(pose.header.frame_id, "fr3_link0");
    let statics: Vec<TransformStamped> = on(TOPIC_TF_STATIC)
        .flat_map(|m| decode_tf(&m.3).unwrap())
        .collect();
    let camera = statics
        .iter()
        .find(|t| t.child_frame_id == camera_frame(DEFAULT_CAMERA))
        .unwrap();
    assert_eq!(camera.header.frame_id, "fr3_link0");
    let robot = Robot::from_urdf_str(FR3_URDF).unwrap();
    let fixed = robot
        .joints
        .iter()
        .filter(|j| j.kind == crate::robot::JointKind::Fixed)
        .count();
    assert_eq!(statics.len(), fixed + 1);

    // One /tf message per step, one transform per published joint, moving with the arm.
    let tf: Vec<_> = on(TOPIC_TF).collect();
    assert_eq!(tf.len(), episode.steps.len());
    let first = decode_tf(&tf[0].3).unwrap();
    let last = decode_tf(&tf[tf.len() - 1].3).unwrap();
    assert_eq!(first.len(), 9);
    let link1 = |ts: &[TransformStamped]| {
        ts.iter()
            .find(|t| t.child_frame_id == "fr3_link1")
            .map(|t| (t.header.frame_id.clone(), t.rotation_xyzw))
            .unwrap()
    };
    assert_eq!(link1(&first).0, "fr3_link0");
    assert_ne!(link1(&first).1, link1(&last).1, "the model moves");
}

#[test]
fn an_fr3_episode_reads_back_as_written() {
    let episode = fr3_episode();
    let bytes = episode_to_mcap_bytes(&episode, DEFAULT_CAMERA, &WriterOptions::default()).unwrap();
    let again = episode_to_mcap_bytes(&episode, DEFAULT_CAMERA, &WriterOptions::default()).unwrap();
    assert_eq!(bytes, again, "deterministic");
    let (back, _) =
        read_episode_bytes(&bytes, Path::new("fr3.mcap"), &ReadOptions::default()).unwrap();
    assert_eq!(back.steps.len(), episode.steps.len());
    for (a, b) in back.steps.iter().zip(&episode.steps) {
        assert_eq!(a.joint_positions_rad, b.joint_positions_rad);
        assert_eq!(a.gripper_width_m, b.gripper_width_m);
    }
    let extrinsics =
        back.camera.base_T_camera.to_homogeneous() - episode.camera.base_T_camera.to_homogeneous();
    assert!(extrinsics.norm() < 1e-12);
}

#[test]
fn without_a_usable_urdf_the_joints_keep_generic_names_in_base() {
    // The synthetic URDF has one link: no chain of seven joints.
    let episode = synthetic_episode(&SyntheticSpec::default());
    let bytes = episode_to_mcap_bytes(&episode, DEFAULT_CAMERA, &WriterOptions::default()).unwrap();
    let all = messages(&bytes);
    assert!(!all.iter().any(|m| m.0 == TOPIC_TF));
    let joints = all.iter().find(|m| m.0 == TOPIC_JOINT_STATES).unwrap();
    let joints = JointState::decode(&joints.3).unwrap();
    assert_eq!(joints.name, default_joint_names(7));
    assert_eq!(joints.header.frame_id, BASE_FRAME);
    assert_eq!(
        all.iter()
            .filter(|m| m.0 == TOPIC_ROBOT_DESCRIPTION)
            .count(),
        1
    );
}
