//! Tests of the MCAP episode reader: round trips, damaged files, every refusal named.

use super::*;
use crate::episode::recording::mcap_writer::{
    ChunkCompression, EpisodeWriter, WriterOptions, default_joint_names, episode_to_mcap_bytes,
};
use crate::episode::recording::resample::Interpolation;
use crate::episode::recording::ros2_messages::*;
use crate::episode::synthetic::{SyntheticSpec, synthetic_ee_pose, synthetic_episode};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CAM: &str = DEFAULT_CAMERA;

fn episode() -> Episode {
    synthetic_episode(&SyntheticSpec::default())
}

fn read(bytes: &[u8], options: &ReadOptions) -> Result<(Episode, ReadReport), EpisodeError> {
    read_episode_bytes(bytes, Path::new("test.mcap"), options)
}

fn assert_same(a: &Episode, b: &Episode) {
    assert_eq!(a.meta, b.meta);
    assert_eq!(a.urdf, b.urdf);
    assert_eq!(a.steps.len(), b.steps.len());
    let ca = (a.camera.width, a.camera.height, a.camera.fx, a.camera.cy);
    assert_eq!(
        ca,
        (b.camera.width, b.camera.height, b.camera.fx, b.camera.cy)
    );
    let extrinsic =
        a.camera.base_T_camera.to_homogeneous() - b.camera.base_T_camera.to_homogeneous();
    assert!(extrinsic.norm() < 1e-12);
    for (x, y) in a.steps.iter().zip(&b.steps) {
        assert_eq!(x.time_ns, y.time_ns);
        assert_eq!(x.image, y.image);
        assert_eq!(x.joint_positions_rad, y.joint_positions_rad);
        assert_eq!(x.action, y.action);
        assert_eq!(x.gripper_width_m, y.gripper_width_m);
        let d = x.ee_pose.to_homogeneous() - y.ee_pose.to_homogeneous();
        assert!(d.norm() < 1e-12, "{d}");
    }
}

#[test]
fn round_trip_on_every_writer_option() {
    let original = episode();
    for compression in [
        ChunkCompression::Zstd,
        ChunkCompression::Lz4,
        ChunkCompression::None,
    ] {
        for chunked in [true, false] {
            for summary in [true, false] {
                let options = WriterOptions {
                    compression,
                    chunked,
                    summary,
                    chunk_size_bytes: 8 << 10, // several chunks
                    ..Default::default()
                };
                let bytes = episode_to_mcap_bytes(&original, CAM, &options).unwrap();
                let again = episode_to_mcap_bytes(&original, CAM, &options).unwrap();
                assert_eq!(bytes, again, "deterministic bytes for {options:?}");
                let footer = mcap::read::footer(&bytes).unwrap();
                assert_eq!(footer.summary_start != 0, summary, "{options:?}");
                let (back, report) = read(&bytes, &ReadOptions::default()).unwrap();
                assert_same(&original, &back);
                assert!(report.gaps.is_empty() && report.ignored_topics.is_empty());
                assert_eq!(report.messages[&image_topic(CAM)], original.steps.len());
            }
        }
    }
}

/// One message to write: stream, step index, log time relative to the episode start.
#[derive(Clone, Copy)]
struct Event {
    stream: &'static str,
    step: usize,
    time_ns: u64,
}

fn write_events(
    episode: &Episode,
    events: &[Event],
    extra: impl Fn(&mut EpisodeWriter),
) -> Vec<u8> {
    let options = WriterOptions::default();
    let mut w = EpisodeWriter::new(Path::new("test.mcap"), &options).unwrap();
    w.write_camera(CAM, 0, &episode.camera).unwrap();
    w.write_instruction(0, &episode.meta.instruction).unwrap();
    extra(&mut w);
    let names = default_joint_names(7);
    for e in events {
        let s = &episode.steps[e.step];
        match e.stream {
            "image" => w.write_image(CAM, e.time_ns, &s.image).unwrap(),
            "joints" => w
                .write_joint_state(e.time_ns, &names, &s.joint_positions_rad)
                .unwrap(),
            // The pose is the true path at the message's own time (a jittered sensor).
            "pose" => {
                let t_s = (e.time_ns as f64 - 1e9) / 1e9;
                w.write_ee_pose(e.time_ns, &synthetic_ee_pose(t_s)).unwrap()
            }
            "gripper" => w.write_gripper_width(e.time_ns, s.gripper_width_m).unwrap(),
            "action" => w.write_action(e.time_ns, &s.action).unwrap(),
            other => panic!("unknown stream {other}"),
        }
    }
    w.finish(&episode.meta, 10.0, episode.urdf.as_deref())
        .unwrap()
}

const STREAMS: [&str; 5] = ["image", "joints", "pose", "gripper", "action"];

fn events(episode: &Episode, jitter_ns: u64, seed: u64, drop: &[(&str, usize)]) -> Vec<Event> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for (k, step) in episode.steps.iter().enumerate() {
        for stream in STREAMS {
            // Commands pin the control clock; the sensors jitter by up to ±jitter_ns.
            let jitter = jitter_ns as i64;
            let offset = if stream == "action" || jitter == 0 {
                0
            } else {
                rng.random_range(-jitter..=jitter)
            };
            if drop.contains(&(stream, k)) {
                continue;
            }
            let time_ns = (step.time_ns as i64 + 1_000_000_000 + offset) as u64;
            out.push(Event {
                stream,
                step: k,
                time_ns,
            });
        }
    }
    out
}

#[test]
fn messages_out_of_log_time_order_read_like_sorted_ones() {
    let original = episode();
    let mut evs = events(&original, 0, 0, &[]);
    let sorted = read(
        &write_events(&original, &evs, |_| {}),
        &ReadOptions::default(),
    )
    .unwrap()
    .0;
    evs.reverse();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for i in (1..evs.len()).rev() {
        evs.swap(i, rng.random_range(0..=i));
    }
    let shuffled = read(
        &write_events(&original, &evs, |_| {}),
        &ReadOptions::default(),
    )
    .unwrap()
    .0;
    assert_same(&sorted, &shuffled);
    assert_same(&original, &sorted);
}

#[test]
fn jitter_and_single_drops_resample_within_the_skew() {
    let original = episode();
    let jitter = 20_000_000; // ±20 ms
    let evs = events(
        &original,
        jitter,
        1,
        &[("image", 5), ("pose", 7), ("joints", 7)],
    );
    let bytes = write_events(&original, &evs, |_| {});
    let (nearest, report) = read(
        &bytes,
        &ReadOptions {
            // One dropped message leaves its neighbours up to 100 ms + jitter away.
            resample: ResampleRule {
                interpolation: Interpolation::Nearest,
                max_skew_ns: 130_000_000,
            },
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(nearest.steps.len(), original.steps.len());
    assert!(report.gaps.is_empty());
    assert!(report.max_skew_ns[TOPIC_EE_POSE] <= 100_000_000 + jitter);
    assert!(
        report.max_skew_ns[&image_topic(CAM)] > jitter,
        "the dropped frame is bridged"
    );
    // Tick 5 has no frame of its own: the nearest frame is step 4's or step 6's.
    let frame5 = &nearest.steps[5].image;
    assert!(*frame5 == original.steps[4].image || *frame5 == original.steps[6].image);
    // Linear: a pose between two samples is their interpolation, so at tick 7 (its own
    // sample dropped) it lies close to the true smooth path (the path is nearly linear
    // over 0.2 s) and at a jittered tick it is closer than the nearest sample.
    let linear_rule = ResampleRule {
        interpolation: Interpolation::Linear,
        max_skew_ns: 130_000_000,
    };
    let (linear, _) = read(
        &bytes,
        &ReadOptions {
            resample: linear_rule,
            ..Default::default()
        },
    )
    .unwrap();
    let error_at = |e: &Episode, k: usize| {
        (e.steps[k].ee_pose.translation.vector - original.steps[k].ee_pose.translation.vector)
            .norm()
    };
    assert!(error_at(&linear, 7) < 0.003, "{}", error_at(&linear, 7));
    let total = |e: &Episode| {
        (0..original.steps.len())
            .map(|k| error_at(e, k))
            .sum::<f64>()
    };
    assert!(
        total(&linear) < total(&nearest),
        "{} vs {}",
        total(&linear),
        total(&nearest)
    );
}

#[test]
fn long_gaps_fail_or_drop_steps_as_asked() {
    let original = episode();
    let drop: Vec<(&str, usize)> = (8..11).map(|k| ("image", k)).collect();
    let bytes = write_events(&original, &events(&original, 0, 0, &drop), |_| {});
    let options = ReadOptions::default();
    match read(&bytes, &options) {
        Err(EpisodeError::Gap {
            topic,
            from_ns,
            to_ns,
            missing_steps,
            ..
        }) => {
            assert_eq!(topic, image_topic(CAM));
            // Ticks 8, 9, 10 lack frames; 8 and 10 are within 100 ms of 7 and 11: only 9.
            assert_eq!(
                (from_ns, to_ns, missing_steps),
                (900_000_000, 900_000_000, 1)
            );
        }
        other => panic!("expected a gap error, got {other:?}"),
    }
    let (episode, report) = read(
        &bytes,
        &ReadOptions {
            on_gap: GapPolicy::DropSteps,
            ..options
        },
    )
    .unwrap();
    assert_eq!(report.dropped_steps, vec![9]);
    assert_eq!(episode.steps.len(), original.steps.len() - 1);
    assert_eq!(episode.steps[9].time_ns, 1_000_000_000);
}

#[test]
fn extra_topics_are_ignored_and_a_second_camera_is_chosen_by_name() {
    let original = episode();
    let evs = events(&original, 0, 0, &[]);
    let bytes = write_events(&original, &evs, |w| {
        w.write_camera("wrist", 0, &original.camera).unwrap();
        for (k, s) in original.steps.iter().enumerate() {
            let mut frame = s.image.clone();
            frame.set(0, 0, [k as u8, 255, 0]);
            w.write_image("wrist", s.time_ns + 1_000_000_000, &frame)
                .unwrap();
        }
        w.write_message("/diagnostics", Ros2Type::String, 5, &encode_string("ok"))
            .unwrap();
    });
    let (main, report) = read(&bytes, &ReadOptions::default()).unwrap();
    assert_same(&original, &main);
    assert!(report.ignored_topics.contains(&"/diagnostics".to_string()));
    assert!(report.ignored_topics.contains(&image_topic("wrist")));
    let (wrist, _) = read(
        &bytes,
        &ReadOptions {
            camera: "wrist".into(),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(wrist.steps[3].image.get(0, 0), [3, 255, 0]);
    let error = read(
        &bytes,
        &ReadOptions {
            camera: "left".into(),
            ..Default::default()
        },
    )
    .unwrap_err();
    // Both topics of the camera are missing: one report lists the two.
    assert_eq!(error.problems().len(), 2, "{error}");
    match error.problems()[0] {
        EpisodeError::MissingTopic {
            topic, available, ..
        } => {
            assert_eq!(*topic, image_topic("left"));
            assert!(available.contains(&image_topic("wrist")));
        }
        other => panic!("expected a missing topic, got {other:?}"),
    }
}

#[test]
fn truncated_files_are_typed_errors_naming_the_last_message() {
    let options = WriterOptions {
        chunk_size_bytes: 8 << 10,
        ..Default::default()
    };
    let bytes = episode_to_mcap_bytes(&episode(), CAM, &options).unwrap();
    for cut in [bytes.len() / 2, bytes.len() - 1, bytes.len() - 30, 20] {
        match read(&bytes[..cut], &ReadOptions::default()) {
            Err(EpisodeError::Truncated { after, .. }) => {
                if cut == bytes.len() / 2 {
                    assert!(
                        after.topic.is_some() && after.log_time_ns.is_some(),
                        "{after:?}"
                    );
                }
            }
            other => panic!("cut at {cut}: expected truncation, got {other:?}"),
        }
    }
    // Every prefix is an error, never a panic.
    for cut in (0..bytes.len()).step_by(97) {
        assert!(read(&bytes[..cut], &ReadOptions::default()).is_err());
    }
}

#[test]
fn a_flipped_byte_is_a_crc_error_and_random_damage_never_panics() {
    let options = WriterOptions {
        compression: ChunkCompression::None,
        ..Default::default()
    };
    let bytes = episode_to_mcap_bytes(&episode(), CAM, &options).unwrap();
    let mut damaged = bytes.clone();
    let middle = damaged.len() / 3;
    damaged[middle] ^= 0x5a;
    match read(&damaged, &ReadOptions::default()) {
        Err(EpisodeError::BadCrc { section, .. }) => assert_eq!(section, "chunk"),
        other => panic!("expected a CRC error, got {other:?}"),
    }
    // Unchunked: a flipped message byte is caught by the data-section CRC.
    let options = WriterOptions {
        chunked: false,
        ..Default::default()
    };
    let bytes = episode_to_mcap_bytes(&episode(), CAM, &options).unwrap();
    let mut damaged = bytes.clone();
    damaged[bytes.len() / 2] ^= 0x01;
    assert!(matches!(
        read(&damaged, &ReadOptions::default()),
        Err(EpisodeError::BadCrc {
            section: "data section",
            ..
        })
    ));
    // A flipped byte in the summary section.
    let mut damaged = bytes.clone();
    // The last copy of a schema text is the one repeated in the summary.
    let summary_byte = bytes.windows(9).rposition(|w| w == b"int32 sec").unwrap();
    damaged[summary_byte] ^= 0x01;
    assert!(matches!(
        read(&damaged, &ReadOptions::default()),
        Err(EpisodeError::BadCrc {
            section: "summary section",
            ..
        })
    ));
    // A flipped byte inside the URDF attachment (the last copy of the URDF: the first is the
    // `/robot_description` message).
    let mut damaged = bytes.clone();
    let at = bytes.windows(9).rposition(|w| w == b"<robot na").unwrap();
    damaged[at + 3] ^= 0x01;
    assert!(matches!(
        read(&damaged, &ReadOptions::default()),
        Err(EpisodeError::BadCrc {
            section: "attachment",
            ..
        })
    ));
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for compression in [
        ChunkCompression::None,
        ChunkCompression::Zstd,
        ChunkCompression::Lz4,
    ] {
        for chunked in [true, false] {
            let options = WriterOptions {
                compression,
                chunked,
                chunk_size_bytes: 8 << 10,
                ..Default::default()
            };
            let bytes = episode_to_mcap_bytes(&episode(), CAM, &options).unwrap();
            for _ in 0..200 {
                let mut damaged = bytes.clone();
                for _ in 0..3 {
                    let i = rng.random_range(0..damaged.len());
                    damaged[i] = rng.random();
                }
                let _ = read(&damaged, &ReadOptions::default());
            }
        }
    }
}

#[test]
fn missing_topics_non_monotonic_clocks_and_nan_poses_are_named() {
    let original = episode();
    let no_gripper: Vec<Event> = events(&original, 0, 0, &[])
        .into_iter()
        .filter(|e| e.stream != "gripper")
        .collect();
    match read(
        &write_events(&original, &no_gripper, |_| {}),
        &ReadOptions::default(),
    ) {
        Err(EpisodeError::MissingTopic { topic, .. }) => assert_eq!(topic, TOPIC_GRIPPER_WIDTH),
        other => panic!("expected a missing topic, got {other:?}"),
    }

    // Joint states whose header stamp jumps back while the log time advances.
    let evs: Vec<Event> = events(&original, 0, 0, &[])
        .into_iter()
        .filter(|e| e.stream != "joints")
        .collect();
    let bytes = write_events(&original, &evs, |w| {
        for k in 0..original.steps.len() as u64 {
            let log = 1_000_000_000 + k * 100_000_000;
            let stamp = if k == 6 {
                1_700_000_000_000_000_000
            } else {
                1_700_000_000_000_000_000 + log
            };
            let message = JointState {
                header: Header {
                    stamp_ns: stamp,
                    frame_id: BASE_FRAME.into(),
                },
                name: default_joint_names(7),
                position: vec![0.0; 7],
                velocity: vec![],
                effort: vec![],
            };
            w.write_message(
                TOPIC_JOINT_STATES,
                Ros2Type::JointState,
                log,
                &message.encode(),
            )
            .unwrap();
        }
    });
    match read(&bytes, &ReadOptions::default()) {
        Err(error @ EpisodeError::NonMonotonicClock { .. }) => {
            let EpisodeError::NonMonotonicClock { ref place, .. } = error else {
                unreachable!()
            };
            assert_eq!(place.topic.as_deref(), Some(TOPIC_JOINT_STATES));
            assert_eq!(
                place.log_time_ns,
                Some(1_700_000_000_000_000_000 + 1_600_000_000)
            );
            let text = error.to_string();
            assert!(
                text.contains("test.mcap") && text.contains(TOPIC_JOINT_STATES),
                "{text}"
            );
        }
        other => panic!("expected a clock error, got {other:?}"),
    }

    let mut nan = original.clone();
    nan.steps[4].ee_pose.translation.vector.y = f64::NAN;
    let bytes = episode_to_mcap_bytes(&nan, CAM, &WriterOptions::default()).unwrap();
    match read(&bytes, &ReadOptions::default()) {
        Err(EpisodeError::NonFinite { place, field, .. }) => {
            assert_eq!(field, "ee_pose.pose");
            assert_eq!(place.topic.as_deref(), Some(TOPIC_EE_POSE));
            assert_eq!(
                place.log_time_ns,
                Some(1_700_000_000_000_000_000 + 400_000_000)
            );
        }
        other => panic!("expected a NaN error, got {other:?}"),
    }
}

/// The layout the episode writer moves to (viewer-friendly): joints named as the URDF names
/// them with the finger joints beside them, and the camera placed from the URDF's root link.
/// The default mapping reads it as it reads the legacy layout: the 7 arm joints by name, the
/// extrinsics composed from `fr3_link0`.
#[test]
fn urdf_joint_names_fingers_and_a_root_link_base_frame_read_by_default() {
    let original = episode();
    let options = WriterOptions::default();
    let mut w = EpisodeWriter::new(Path::new("test.mcap"), &options).unwrap();
    let pose = original.camera.base_T_camera;
    let t = pose.translation.vector;
    let q = pose.rotation.into_inner();
    let c = &original.camera;
    let info = CameraInfo {
        header: Header {
            stamp_ns: 1_700_000_000_000_000_000,
            frame_id: camera_frame(CAM),
        },
        height: c.height,
        width: c.width,
        distortion_model: "plumb_bob".into(),
        d: c.distortion.to_vec(),
        k: [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    };
    w.write_message(
        &camera_info_topic(CAM),
        Ros2Type::CameraInfo,
        0,
        &info.encode(),
    )
    .unwrap();
    let tf = |parent: &str, child: &str, xyz: [f64; 3], xyzw: [f64; 4]| TransformStamped {
        header: Header {
            stamp_ns: 1_700_000_000_000_000_000,
            frame_id: parent.into(),
        },
        child_frame_id: child.into(),
        translation_m: xyz,
        rotation_xyzw: xyzw,
    };
    w.write_message(
        TOPIC_TF_STATIC,
        Ros2Type::TfMessage,
        0,
        &encode_tf(&[
            tf(
                "fr3_link0",
                "camera_link",
                [t.x, t.y, t.z],
                [q.i, q.j, q.k, q.w],
            ),
            tf(
                "camera_link",
                &camera_frame(CAM),
                [0.0; 3],
                [0.0, 0.0, 0.0, 1.0],
            ),
        ]),
    )
    .unwrap();
    w.write_instruction(0, &original.meta.instruction).unwrap();
    let mut names: Vec<String> = (1..=7).map(|i| format!("fr3_joint{i}")).collect();
    names.push("fr3_finger_joint1".into());
    names.push("fr3_finger_joint2".into());
    for s in &original.steps {
        let time = s.time_ns;
        let mut positions = s.joint_positions_rad.clone();
        positions.extend([s.gripper_width_m / 2.0; 2]);
        w.write_image(CAM, time, &s.image).unwrap();
        w.write_joint_state(time, &names, &positions).unwrap();
        w.write_ee_pose(time, &s.ee_pose).unwrap();
        w.write_gripper_width(time, s.gripper_width_m).unwrap();
        w.write_action(time, &s.action).unwrap();
    }
    let bytes = w
        .finish(&original.meta, 10.0, Some(crate::robot::FR3_URDF))
        .unwrap();
    let (back, _) = read(&bytes, &ReadOptions::default()).unwrap();
    assert_eq!(back.steps.len(), original.steps.len());
    for (a, b) in back.steps.iter().zip(&original.steps) {
        assert_eq!(a.joint_positions_rad, b.joint_positions_rad);
    }
    let d = back.camera.base_T_camera.to_homogeneous() - pose.to_homogeneous();
    assert!(d.norm() < 1e-9, "{d}");
}

/// A recording without the `robot.urdf` attachment takes its URDF from `/robot_description`
/// (what `ros2 bag record` keeps of robot_state_publisher's latched topic), which counts as read;
/// with both, the attachment is the one kept.
#[test]
fn the_urdf_comes_from_robot_description_when_there_is_no_attachment() {
    let mut original = episode();
    let urdf = original
        .urdf
        .take()
        .expect("the synthetic episode has a URDF");
    let published = events(&original, 0, 1, &[]);
    let bytes = write_events(&original, &published, |w| {
        w.write_robot_description(0, &urdf).unwrap()
    });
    let (back, report) = read(&bytes, &ReadOptions::default()).unwrap();
    assert_eq!(back.urdf.as_deref(), Some(urdf.as_str()));
    assert!(
        report.ignored_topics.is_empty(),
        "{:?}",
        report.ignored_topics
    );
    assert_eq!(report.messages[TOPIC_ROBOT_DESCRIPTION], 1);

    original.urdf = Some(urdf.clone());
    let other = urdf.replace("fr3", "other_robot");
    let bytes = write_events(&original, &published, |w| {
        w.write_robot_description(0, &other).unwrap()
    });
    let (back, _) = read(&bytes, &ReadOptions::default()).unwrap();
    assert_eq!(back.urdf.as_deref(), Some(urdf.as_str()));
}
