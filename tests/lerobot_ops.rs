//! LeRobot datasets through the command line: teleop episodes exported by
//! `data.lerobot_export`, read back with pyarrow (the frame count, the features, the episode
//! index), and read in again by `data.lerobot_dataset` as the same training rows and
//! statistics as `data.real_dataset` makes from the episodes.

use crate::pipeline_ops::build;
use std::process::Command;

const NODES: &str = r#"
[node.teleop]
op = "world.teleop"
in = { robot = "robot.out", camera = "camera.out" }
task = "cube_pad"
episodes = 3
seed = 7
image_width = 16
image_height = 16

[node.real]
op = "data.real_dataset"
in = { episodes = "teleop.episodes", camera = "camera.out" }
image_width = 8
image_height = 8

[node.export]
op = "data.lerobot_export"
in = { episodes = "teleop.episodes", camera = "camera.out" }

[node.back]
op = "data.lerobot_dataset"
in = { dataset = "export.dataset", camera = "camera.out" }
image_width = 8
image_height = 8

[node.back_recorded_camera]
op = "data.lerobot_dataset"
in = { dataset = "export.dataset" }
image_width = 8
image_height = 8
n_real = 2
"#;

/// Whether the Python checks run: `pyarrow` importable, or `GRA_REPRO_PYTHON_TESTS=1` (CI),
/// which makes a missing module a failure.
fn python_has(module: &str) -> bool {
    let found = Command::new("python3")
        .args(["-c", &format!("import {module}")])
        .status()
        .is_ok_and(|s| s.success());
    if !found && std::env::var("GRA_REPRO_PYTHON_TESTS").as_deref() == Ok("1") {
        panic!("GRA_REPRO_PYTHON_TESTS=1 but python3 cannot import {module}");
    }
    if !found {
        eprintln!("skipped: python3 cannot import {module} (pip install {module})");
    }
    found
}

#[test]
fn an_exported_dataset_reads_back_with_pyarrow_and_as_the_same_training_rows() {
    let built = build(&[NODES]);
    // Read in again: the same rows and statistics as from the MCAP episodes.
    assert_eq!(
        built.bytes("back", "dataset"),
        built.bytes("real", "dataset")
    );
    assert_eq!(built.bytes("back", "stats"), built.bytes("real", "stats"));
    // Without a camera input the recorded one is used; the recipe's is the same camera.
    let first_two = gra_repro::episode::TrainingDataset::from_bytes(
        &built.bytes("back_recorded_camera", "dataset"),
        std::path::Path::new("back_recorded_camera.dataset"),
    )
    .unwrap();
    assert_eq!(first_two.info.episode_ids.len(), 2);

    if !python_has("pyarrow") {
        return;
    }
    let dir = built.path("export", "dataset");
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/check_lerobot_export.py"
    );
    let output = Command::new("python3")
        .arg(script)
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let seen: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let lengths: Vec<u64> = (seen["episode_lengths"].as_array().unwrap().iter())
        .map(|v| v.as_u64().unwrap())
        .collect();
    let frames: u64 = lengths.iter().sum();
    assert_eq!(lengths.len(), 3, "{seen}");
    assert_eq!(seen["codebase_version"], "v3.0");
    assert_eq!(seen["frames"], frames);
    assert_eq!(seen["total_frames"], frames);
    assert_eq!(seen["row_groups"], 3, "one row group per episode");
    let want_episode_index: Vec<u64> = (lengths.iter().enumerate())
        .flat_map(|(e, &n)| std::iter::repeat_n(e as u64, n as usize))
        .collect();
    assert_eq!(seen["episode_index"], serde_json::json!(want_episode_index));
    assert_eq!(seen["index_is_0_to_n"], true);
    assert_eq!(
        seen["dataset_from_index"],
        serde_json::json!([0, lengths[0], lengths[0] + lengths[1]])
    );
    assert_eq!(
        seen["columns"],
        serde_json::json!([
            "observation.images.third_person",
            "observation.state",
            "observation.ee_pose",
            "observation.waypoints",
            "observation.waypoints_valid",
            "action",
            "timestamp",
            "frame_index",
            "episode_index",
            "index",
            "task_index"
        ])
    );
    assert_eq!(seen["columns"], seen["features"]);
    assert_eq!(
        seen["tasks"],
        serde_json::json!(["put the cube on the pad"])
    );
    assert_eq!(seen["tasks_pandas_index"], serde_json::json!(["task"]));
    assert_eq!(seen["state_type"], "fixed_size_list<item: double>[8]");
    assert_eq!(seen["image_type"], "struct<bytes: binary, path: string>");
    assert_eq!(seen["image_is_png"], true);
    assert_eq!(seen["image_path"], serde_json::Value::Null);
}

#[test]
fn a_dataset_of_an_older_lerobot_format_fails_the_plan_naming_the_file_and_the_fix() {
    let project = crate::support::Project::new();
    project.write(
        "old/meta/info.json",
        r#"{"codebase_version": "v2.1", "fps": 30, "data_path": "x", "features": {}}"#,
    );
    project.write(
        "recipes/in.toml",
        r#"[node.old]
op = "source"
path = "../old"

[node.back]
op = "data.lerobot_dataset"
in = { dataset = "old.out" }
"#,
    );
    let output = project.run(&["run", "recipes/in.toml"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{stderr}");
    assert!(
        stderr.contains("`old/meta/info.json`: codebase_version is `v2.1`, not `v3.0`"),
        "{stderr}"
    );
    assert!(stderr.contains("convert_dataset_v21_to_v30"), "{stderr}");
}

/// LeRobot's own dataset of two Franka episodes (`tests/fixtures/write_lerobot_foreign.py`):
/// images, joints + a [0, 1] gripper with 1 closed, joint-velocity actions, no EE pose.
const FOREIGN: &str = r#"
[node.foreign]
op = "source"
path = "ROOT/tests/fixtures/lerobot_foreign"

[node.mapped]
op = "data.lerobot_dataset"
in = { dataset = "foreign.out", camera = "camera.out", robot = "robot.out" }
task = "cube_pad"
image_width = 8
image_height = 8
features = { image = "observation.images.front", gripper = { scale_m = -0.08, offset_m = 0.08 } }
"#;

#[test]
fn a_dataset_lerobot_wrote_enters_as_d_real_through_a_feature_mapping() {
    let nodes = FOREIGN.replace("ROOT", env!("CARGO_MANIFEST_DIR"));
    let built = build(&[nodes.as_str()]);
    let dataset = gra_repro::episode::TrainingDataset::from_bytes(
        &built.bytes("mapped", "dataset"),
        std::path::Path::new("mapped.dataset"),
    )
    .unwrap();
    assert_eq!(
        dataset.info.episode_ids,
        ["episode_000000", "episode_000001"]
    );
    assert_eq!(
        dataset.info.instructions,
        ["pick up the red cube", "put the cube on the pad"]
    );
    // 13 + 11 transitions, the arm moving at every one.
    assert_eq!(dataset.len(), 24);
    // Derived gripper commands: open, then closed halfway through each episode.
    let stats = dataset.info.action_stats.as_ref().unwrap();
    assert_eq!((stats.min[6], stats.max[6]), (0.0, 1.0), "{stats:?}");
}

#[test]
fn a_mapped_dataset_without_a_camera_fails_the_plan_at_the_node() {
    let project = crate::support::Project::new();
    let nodes = FOREIGN
        .replace("ROOT", env!("CARGO_MANIFEST_DIR"))
        .replace(r#"camera = "camera.out", "#, "");
    project.write(
        "recipes/in.toml",
        &format!("{}{nodes}", crate::pipeline_ops::sources()),
    );
    let output = project.run(&["plan", "recipes/in.toml"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{stderr}");
    assert!(stderr.contains("features"), "{stderr}");
    assert!(stderr.contains("connect input `camera`"), "{stderr}");
    // Without `features`, a source folder of a dataset gra-repro did not write.
    let unmapped = FOREIGN
        .replace("ROOT", env!("CARGO_MANIFEST_DIR"))
        .split("features =")
        .next()
        .unwrap()
        .replace(r#"task = "cube_pad""#, "");
    project.write(
        "recipes/in.toml",
        &format!("{}{unmapped}", crate::pipeline_ops::sources()),
    );
    let output = project.run(&["plan", "recipes/in.toml"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{stderr}");
    assert!(
        stderr.contains("was not written by gra-repro (no `meta/gra_repro.toml`)"),
        "{stderr}"
    );
}

#[test]
fn a_video_dataset_lerobot_wrote_enters_as_the_same_rows_but_for_the_frames() {
    if !gra_repro::episode::dataset::lerobot::video::ffmpeg_runs() {
        assert!(
            std::env::var("GRA_REPRO_FFMPEG_TESTS").as_deref() != Ok("1"),
            "GRA_REPRO_FFMPEG_TESTS=1 but ffmpeg does not run"
        );
        eprintln!("skipped: ffmpeg is not installed");
        return;
    }
    let images = FOREIGN.replace("ROOT", env!("CARGO_MANIFEST_DIR"));
    let video = images
        .replace("lerobot_foreign", "lerobot_foreign_video")
        .replace("[node.foreign]", "[node.foreign_video]")
        .replace("foreign.out", "foreign_video.out")
        .replace("[node.mapped]", "[node.mapped_video]");
    let built = build(&[images.as_str(), video.as_str()]);
    let read = |node: &str| {
        gra_repro::episode::TrainingDataset::from_bytes(
            &built.bytes(node, "dataset"),
            std::path::Path::new(node),
        )
        .unwrap()
    };
    let (from_images, from_video) = (read("mapped"), read("mapped_video"));
    assert_eq!(from_video.info.episode_ids, from_images.info.episode_ids);
    assert_eq!(from_video.len(), from_images.len());
    // The same actions (joints, FK, Δa); the frames are the AV1 copies.
    assert_eq!(
        built.bytes("mapped_video", "stats"),
        built.bytes("mapped", "stats")
    );
    assert_ne!(
        built.bytes("mapped_video", "dataset"),
        built.bytes("mapped", "dataset")
    );
}
