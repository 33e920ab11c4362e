//! RLDS datasets through the command line: teleop episodes exported by `data.rlds_export`,
//! the same bytes from a fresh store, `export --to` laid out for `tfds.builder_from_directory`,
//! and, with `GRA_REPRO_TFDS_TESTS=1` (CI installs TensorFlow and tensorflow_datasets), read
//! back with `tensorflow_datasets` and compared step for step with the source episodes
//! (`tests/fixtures/check_rlds_export.py`). Without it the TFDS check is skipped with a
//! printed reason. A native Franka + RealSense rosbag2 folder reaches it too, with only the
//! mapping `episode mapping-template` wrote.

use crate::pipeline_ops::{build, build_in, sources};
use crate::support::Project;
use gra_repro::artifact_formats::episode_tree::{read_episode_tree, read_recordings};
use gra_repro::artifact_formats::sources::{camera_from_bytes, robot_from_bytes};
use gra_repro::episode::{Episode, EpisodeMapping, ReadOptions, ReadSetup};
use serde_json::{Value, json};
use std::path::Path;
use std::process::Command;

const NAME: &str = "gra_cube_pad_real";
const HORIZON: usize = 4;

const NODES: &str = r#"
[node.teleop]
op = "world.teleop"
in = { robot = "robot.out", camera = "camera.out" }
task = "cube_pad"
episodes = 3
seed = 7
image_width = 16
image_height = 12

[node.rlds]
op = "data.rlds_export"
in = { episodes = "teleop.episodes", camera = "camera.out" }
name = "gra_cube_pad_real"
horizon = 4
"#;

/// What every step of `episodes` must read back as, computed here from the episodes (not by
/// the writer's code): the image's pixels, the state (EE position, roll-pitch-yaw, two fingers
/// at half the opening), joints, action, waypoints, flags and reward.
fn expected(episodes: &[Episode], camera: &gra_repro::camera::Camera, name: &str) -> Value {
    let episodes: Vec<Value> = (episodes.iter())
        .map(|episode| {
            let poses: Vec<_> = episode.steps.iter().map(|s| s.ee_pose).collect();
            let waypoints =
                gra_repro::geometry::waypoints_from_poses(&poses, camera, HORIZON).unwrap();
            let n = episode.steps.len();
            let steps: Vec<Value> = (episode.steps.iter().enumerate())
                .map(|(t, step)| {
                    let p = step.ee_pose.translation.vector;
                    let (roll, pitch, yaw) = step.ee_pose.rotation.euler_angles();
                    let finger = step.gripper_width_m / 2.0;
                    json!({
                        "image": step.image.data,
                        "height": step.image.height,
                        "width": step.image.width,
                        "state": [p.x, p.y, p.z, roll, pitch, yaw, finger, finger],
                        "joint_state": step.joint_positions_rad,
                        "action": step.action,
                        "waypoints": waypoints.targets[t],
                        "waypoints_valid": waypoints.valid[t],
                        "language_instruction": episode.meta.instruction,
                        "is_first": t == 0,
                        "is_last": t + 1 == n,
                        "is_terminal": t + 1 == n,
                        "reward": if t + 1 == n && episode.meta.success { 1.0 } else { 0.0 },
                        "discount": 1.0,
                    })
                })
                .collect();
            json!({
                "episode_id": episode.meta.episode_id,
                "task": episode.meta.task,
                "success": episode.meta.success,
                "steps": steps,
            })
        })
        .collect();
    json!({ "name": name, "version": "1.0.0", "episodes": episodes })
}

/// Whether the TFDS check runs: only with `GRA_REPRO_TFDS_TESTS=1` (CI), where a missing
/// module is a failure.
fn tfds_tests() -> bool {
    if std::env::var("GRA_REPRO_TFDS_TESTS").as_deref() != Ok("1") {
        eprintln!(
            "skipped: the tensorflow_datasets read-back runs with GRA_REPRO_TFDS_TESTS=1 \
             (python3 -m pip install tensorflow-cpu tensorflow-datasets)"
        );
        return false;
    }
    let found = Command::new("python3")
        .args(["-c", "import tensorflow_datasets"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        found,
        "GRA_REPRO_TFDS_TESTS=1 but python3 cannot import tensorflow_datasets"
    );
    true
}

#[test]
fn an_exported_rlds_dataset_reads_back_in_tfds_step_for_step() {
    let built = build(&[NODES]);
    let tree = built.path("rlds", "rlds");
    let version = tree.join(NAME).join("1.0.0");
    let mut names: Vec<String> = std::fs::read_dir(&version)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "dataset_info.json",
            "features.json",
            "gra_cube_pad_real-train.tfrecord-00000-of-00001"
        ]
    );
    let info: Value =
        serde_json::from_slice(&std::fs::read(version.join("dataset_info.json")).unwrap()).unwrap();
    assert_eq!(info["name"], NAME);
    assert_eq!(info["splits"][0]["shardLengths"], json!(["3"]));

    // The same bytes from a fresh store: nothing of the machine, the path or the clock.
    let again = build(&[NODES]);
    assert_eq!(again.digest("rlds", "rlds"), built.digest("rlds", "rlds"));

    // `export --to DIR` writes DIR/rlds/<name>/<version>.
    let project = built.project();
    let exported = project.path().join("exported");
    let output = project.run(&[
        "export",
        "recipes/pipeline.toml",
        "rlds.rlds",
        "--to",
        exported.to_str().unwrap(),
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let exported_version = exported.join("rlds").join(NAME).join("1.0.0");
    assert_eq!(
        std::fs::read(exported_version.join("features.json")).unwrap(),
        std::fs::read(version.join("features.json")).unwrap()
    );

    if !tfds_tests() {
        return;
    }
    let episodes = read_episode_tree(
        &built.path("teleop", "episodes"),
        &ReadOptions::default(),
        None,
    )
    .unwrap();
    let camera_file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/cameras/d435_third_person.toml"
    );
    let camera = camera_from_bytes(&std::fs::read(camera_file).unwrap(), "camera").unwrap();
    let expected_file = project.path().join("expected.json");
    std::fs::write(
        &expected_file,
        expected(&episodes, &camera, NAME).to_string(),
    )
    .unwrap();
    check_with_tfds(&exported.join("rlds"), &expected_file, 3);
}

/// Runs the TFDS read-back script on the data folder `data_dir` (holding `<name>/<version>`).
fn check_with_tfds(data_dir: &Path, expected: &Path, episodes: usize) {
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/check_rlds_export.py"
    );
    let output = Command::new("python3")
        .arg(script)
        .arg(data_dir)
        .arg(expected)
        .env("TF_CPP_MIN_LOG_LEVEL", "2")
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let seen: Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(seen["episodes"], episodes, "{seen}");
    assert_eq!(seen["steps_compared"], seen["steps"], "{seen}");
    assert_eq!(seen["tfds_builder_by_name"], true, "{seen}");
    // TFDS's own serializer writes the same keys, list kinds and values.
    assert_eq!(
        seen["tfds_reserialized_keys"].as_array().map(Vec::len),
        Some(15),
        "{seen}"
    );
}

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn d435() -> gra_repro::camera::Camera {
    let file = format!("{ROOT}/cameras/d435_third_person.toml");
    camera_from_bytes(&std::fs::read(file).unwrap(), "camera").unwrap()
}

/// A native rosbag2 folder (fingers merged into `/joint_states`) with the mapping
/// `episode mapping-template` writes, the task and instruction in the node: the RLDS steps
/// are the recording's steps read through that mapping.
#[test]
fn a_native_bag_with_a_template_mapping_reaches_rlds_and_reads_back_in_tfds() {
    if !crate::user_bags::python_ready() {
        return;
    }
    let project = Project::new();
    crate::user_bags::write_bag(&project, "bags/demo_000", "merged_fingers");
    let output = project.run(&[
        "episode",
        "mapping-template",
        "bags/demo_000",
        "--out",
        "m.toml",
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let instruction = "put the cube on the pad";
    let nodes = format!(
        r#"
[node.bags]
op = "source"
path = "../bags"

[node.mapping]
op = "source"
path = "../m.toml"

[node.rlds]
op = "data.rlds_export"
in = {{ episodes = "bags.out", camera = "camera.out", mapping = "mapping.out", robot = "robot.out" }}
name = "gra_native_real"
horizon = {HORIZON}
task = "cube_pad"
instruction = "{instruction}"
"#
    );
    let root = project.path().to_path_buf();
    let built = build_in(project, &[nodes.as_str()]);
    let tree = built.path("rlds", "rlds");
    assert!(
        tree.join("gra_native_real/1.0.0/dataset_info.json")
            .is_file()
    );
    if !tfds_tests() {
        return;
    }
    let text = std::fs::read_to_string(root.join("m.toml")).unwrap();
    let mut mapping = EpisodeMapping::from_toml(&text, Path::new("m.toml")).unwrap();
    mapping.episode.task = Some("cube_pad".into());
    mapping.episode.instruction = Some(instruction.into());
    let urdf = std::fs::read(format!("{ROOT}/robots/fr3.urdf")).unwrap();
    let (_, robot) = robot_from_bytes(&urdf, "robot").unwrap();
    let setup = ReadSetup {
        mapping: Some(&mapping),
        robot: Some(&robot),
        ..Default::default()
    };
    let episodes =
        read_recordings(&root.join("bags"), &ReadOptions::default(), &setup, None).unwrap();
    assert_eq!(episodes[0].meta.instruction, instruction);
    let expected_file = root.join("expected.json");
    let want = expected(&episodes, &d435(), "gra_native_real");
    std::fs::write(&expected_file, want.to_string()).unwrap();
    check_with_tfds(&tree, &expected_file, 1);
}

#[test]
fn bad_rlds_parameters_fail_the_plan_at_the_field_and_a_too_large_image_size_the_run() {
    let project = Project::new();
    let bad_name = NODES.replace(r#"name = "gra_cube_pad_real""#, r#"name = "GRA-real""#);
    project.write("recipes/in.toml", &format!("{}{bad_name}", sources()));
    let output = project.run(&["plan", "recipes/in.toml"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("`GRA-real` is not a TFDS dataset name"),
        "{stderr}"
    );
    assert!(stderr.contains("gra_cube_pad_real"), "{stderr}");

    let too_large = format!("{NODES}image_size = [32, 32]\n");
    project.write("recipes/in.toml", &format!("{}{too_large}", sources()));
    let output = project.run(&["run", "recipes/in.toml"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("`rlds`: image_size 32×32 is larger than the recorded 16×12"),
        "{stderr}"
    );
    assert!(stderr.contains("frames are only downscaled"), "{stderr}");
}
