//! Bring your own robot: a rosbag2 folder as a Franka FR3 + RealSense D435 rig records it with
//! the stock drivers (written by `tests/fixtures/write_franka_bag.py` with rosbags: raw rgb8
//! images, `fr3_link0` TF, split into two files, no metadata record, no action or gripper-width
//! topic) enters `data.real_dataset` through a `source` node and the shipped mapping, and
//! `episode check` with the same mapping passes it; a wrong bag gets every problem in one
//! report (exit 1, and the pipeline fails naming the user's file without storing anything for
//! the node); an unreadable file is exit 2; a folder of good and bad bags is checked in one
//! report; a bag without a mapping leads to `episode mapping-template`, whose mapping reads it;
//! the rig with the fingers merged into `/joint_states` reads through the shipped mapping and
//! reaches `data.lerobot_export` too. Skipped with a printed reason when python3 lacks
//! rosbags or numpy, unless GRA_REPRO_PYTHON_TESTS=1 (CI) makes that a failure.

use crate::pipeline_ops::build_in;
use crate::support::Project;
use gra_repro::episode::TrainingDataset;
use std::path::Path;
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const INSTRUCTION: &str = "put the cube on the pad";

/// Whether the bag writer can run here; `false` (the test returns) with a printed reason.
pub fn python_ready() -> bool {
    let ready = Command::new("python3")
        .args(["-c", "import rosbags, numpy"])
        .status()
        .is_ok_and(|s| s.success());
    if !ready {
        assert!(
            std::env::var("GRA_REPRO_PYTHON_TESTS").as_deref() != Ok("1"),
            "GRA_REPRO_PYTHON_TESTS=1 but python3 cannot import rosbags and numpy"
        );
        eprintln!("skipped: python3 with rosbags and numpy is not installed");
    }
    ready
}

/// Writes the fixture bag `variant` as the rosbag2 folder `relative` of the project.
pub fn write_bag(project: &Project, relative: &str, variant: &str) {
    let out = project.path().join(relative);
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();
    let status = Command::new("python3")
        .arg(Path::new(ROOT).join("tests/fixtures/write_franka_bag.py"))
        .arg(&out)
        .args(["--variant", variant])
        .status()
        .expect("python3 runs");
    assert!(status.success(), "the bag writer failed");
}

/// `episode check` of `bag` with the shipped mapping, the FR3 URDF and `camera`.
fn check_args<'a>(bag: &'a str, camera: &'a str, mapping: &'a str, robot: &'a str) -> Vec<&'a str> {
    vec![
        "episode",
        "check",
        bag,
        "--mapping",
        mapping,
        "--robot",
        robot,
        "--camera",
        camera,
        "--instruction",
        INSTRUCTION,
    ]
}

fn dataset_node(episodes: &str) -> String {
    format!(
        r#"
[node.bags]
op = "source"
path = "../{episodes}"

[node.mapping]
op = "source"
path = "{ROOT}/mappings/fr3_realsense_d435.toml"

[node.real]
op = "data.real_dataset"
in = {{ episodes = "bags.out", camera = "camera.out", mapping = "mapping.out", robot = "robot.out" }}
image_width = 16
image_height = 16
chunk = {{ length = 4 }}
task = "cube_pad"
instruction = "{INSTRUCTION}"
"#
    )
}

#[test]
fn a_franka_realsense_bag_enters_the_pipeline_through_the_shipped_mapping() {
    if !python_ready() {
        return;
    }
    let project = Project::new();
    write_bag(&project, "bags/demo_000", "good");
    let mapping = format!("{ROOT}/mappings/fr3_realsense_d435.toml");
    let robot = format!("{ROOT}/robots/fr3.urdf");
    let camera = format!("{ROOT}/cameras/d435_third_person.toml");
    insta::assert_snapshot!(
        "user_bag_check_passes",
        project.snapshot(&check_args("bags/demo_000", &camera, &mapping, &robot))
    );
    // `info` on the folder: one line per split file in order, then the folder summarized as
    // one recording (not snapshot: the text holds the rosbags version that wrote the files).
    let info = project.run(&["episode", "info", "bags/demo_000"]);
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(info.status.success(), "{text}");
    assert!(text.starts_with("bags/demo_000: rosbag2 folder, 2 file(s) in recording order"));
    let first = text.find("demo_000_0.mcap").expect("first file");
    assert!(text[first..].contains("demo_000_1.mcap"), "{text}");
    // rosbags writes the whole metadata.yaml into each file's `rosbag2` metadata record: it is
    // shown by its size, not printed.
    assert!(!text.contains("rosbag2_bagfile_information"), "{text}");
    // rosbags' own reader opens the folder too, and reads the messages of both files.
    let per_file: Vec<u64> = (text.lines())
        .filter_map(|l| l.strip_prefix("messages:"))
        .map(|n| n.trim().parse().unwrap())
        .collect();
    assert_eq!(per_file.len(), 1, "{text}");
    let read = Command::new("python3")
        .args([
            "-c",
            "import sys; from pathlib import Path; from rosbags.highlevel import AnyReader\n\
             with AnyReader([Path(sys.argv[1])]) as r: print(sum(1 for _ in r.messages()), r.message_count)",
        ])
        .arg(project.path().join("bags/demo_000"))
        .output()
        .unwrap();
    assert!(
        read.status.success(),
        "{}",
        String::from_utf8_lossy(&read.stderr)
    );
    let total: u64 = per_file.iter().sum();
    assert_eq!(
        String::from_utf8_lossy(&read.stdout).trim(),
        format!("{total} {total}")
    );
    let node = dataset_node("bags");
    let built = build_in(project, &[node.as_str()]);
    let bytes = built.bytes("real", "dataset");
    let dataset = TrainingDataset::from_bytes(&bytes, Path::new("dataset")).unwrap();
    // 3 s from the first to the last sample of every stream at 10 Hz: 30 steps, 29
    // transitions, one row per transition that is not idle (the arm never rests).
    assert_eq!(dataset.info.episode_ids, vec!["demo_000".to_string()]);
    assert_eq!(dataset.info.instructions, vec![INSTRUCTION.to_string()]);
    assert!(
        dataset.len() >= 25 && dataset.len() <= 30,
        "{} rows",
        dataset.len()
    );
    // Waypoints are projected with the recipe's camera (the D435 at 640×480); the recording at
    // 160×120 agrees with it once scaled.
    assert_eq!(
        (dataset.info.camera_width, dataset.info.camera_height),
        (640, 480)
    );
    // The waypoints project: every EE position lies inside the image.
    assert!(
        dataset
            .ee_normalized
            .iter()
            .all(|v| (0.0..=1.0).contains(v)),
        "{:?}",
        &dataset.ee_normalized[..8]
    );
    // The gripper closes halfway through: the derived actions hold both commands.
    let stats = dataset.info.action_stats.as_ref().unwrap();
    assert_eq!((stats.min[6], stats.max[6]), (0.0, 1.0), "{stats:?}");
}

#[test]
fn a_wrong_bag_gets_every_problem_in_one_report_and_the_node_stores_nothing() {
    if !python_ready() {
        return;
    }
    let project = Project::new();
    write_bag(&project, "wrong/demo_bad", "wrong");
    write_bag(&project, "good/demo_000", "good");
    let mapping = format!("{ROOT}/mappings/fr3_realsense_d435.toml");
    let robot = format!("{ROOT}/robots/fr3.urdf");
    let d435 = format!("{ROOT}/cameras/d435_third_person.toml");
    let sim = format!("{ROOT}/cameras/sim_overview.toml");
    // Renamed image topic, no camera_info, a NaN joint: three problems, one report.
    insta::assert_snapshot!(
        "user_bag_wrong_check",
        project.snapshot(&check_args("wrong/demo_bad", &d435, &mapping, &robot))
    );
    // A D435 recording checked against the simulated world's camera.
    insta::assert_snapshot!(
        "user_bag_calibration_mismatch",
        project.snapshot(&check_args("good/demo_000", &sim, &mapping, &robot))
    );
    // The pipeline reports the same problems, naming the user's folder, and stores nothing
    // for the failing node (only the four sources have records).
    let recipe = format!(
        "{}{}",
        crate::pipeline_ops::sources(),
        dataset_node("wrong")
    );
    project.write("recipes/user.toml", &recipe);
    let output = project.run(&["--jobs", "1", "run", "recipes/user.toml"]);
    let text = crate::support::render(project.path(), &output);
    assert_eq!(output.status.code(), Some(1), "{text}");
    // The folder as the user types it from the project: relative, not the absolute path.
    assert!(
        text.contains("failed: wrong/demo_bad: 3 problems"),
        "{text}"
    );
    assert!(
        text.contains("map it with `image = \"/camera/color/image_raw\"`"),
        "{text}"
    );
    assert!(text.contains("gra-repro episode check"), "{text}");
    assert!(
        !text.contains("teleop") && !text.contains("scratch"),
        "{text}"
    );
    let records = std::fs::read_dir(project.store().join("v1/nodes"))
        .unwrap()
        .count();
    assert_eq!(records, 4, "only the sources are stored");
}

#[test]
fn an_unreadable_recording_is_exit_2() {
    if !python_ready() {
        return;
    }
    let project = Project::new();
    write_bag(&project, "bags/demo_000", "good");
    // The second split file cut in the middle of a record.
    let part = project.path().join("bags/demo_000/demo_000_1.mcap");
    let bytes = std::fs::read(&part).unwrap();
    std::fs::write(&part, &bytes[..bytes.len() / 2]).unwrap();
    let mapping = format!("{ROOT}/mappings/fr3_realsense_d435.toml");
    let robot = format!("{ROOT}/robots/fr3.urdf");
    let d435 = format!("{ROOT}/cameras/d435_third_person.toml");
    insta::assert_snapshot!(
        "user_bag_truncated",
        project.snapshot(&check_args("bags/demo_000", &d435, &mapping, &robot))
    );
    let output = project.run(&check_args("bags/missing", &d435, &mapping, &robot));
    assert_eq!(output.status.code(), Some(2));
}

/// `episode check` and `info` of a folder as `data.real_dataset` reads it: five recordings,
/// three valid (one a rig with the fingers merged into `/joint_states`, read through the
/// shipped mapping's fallback) and two bad (a renamed topic, a cut file): one line each, the
/// problems and fixes of the bad ones, a summary, exit 1.
#[test]
fn a_folder_of_three_good_and_two_bad_bags_is_checked_in_one_report() {
    if !python_ready() {
        return;
    }
    let project = Project::new();
    write_bag(&project, "bags/a_good", "good");
    write_bag(&project, "bags/b_merged", "merged_fingers");
    write_bag(&project, "bags/c_good", "good");
    write_bag(&project, "bags/d_wrong", "wrong");
    write_bag(&project, "bags/e_cut", "good");
    let part = project.path().join("bags/e_cut/e_cut_1.mcap");
    let bytes = std::fs::read(&part).unwrap();
    std::fs::write(&part, &bytes[..bytes.len() / 2]).unwrap();
    let mapping = format!("{ROOT}/mappings/fr3_realsense_d435.toml");
    let robot = format!("{ROOT}/robots/fr3.urdf");
    let d435 = format!("{ROOT}/cameras/d435_third_person.toml");
    insta::assert_snapshot!(
        "user_bag_folder_check",
        project.snapshot(&check_args("bags", &d435, &mapping, &robot))
    );
    let mut args = check_args("bags", &d435, &mapping, &robot);
    args.push("--json");
    let output = project.run(&args);
    assert_eq!(output.status.code(), Some(1));
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(
        (report["valid"].as_u64(), report["with_problems"].as_u64()),
        (Some(3), Some(2))
    );
    assert_eq!(report["recordings"].as_array().unwrap().len(), 5);
    // `info` of the folder: one line per recording and a total (the cut one fails it: exit 2).
    std::fs::remove_dir_all(project.path().join("bags/e_cut")).unwrap();
    let info = project.run(&["episode", "info", "bags"]);
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(info.status.success(), "{text}");
    assert_eq!(text.lines().count(), 5, "{text}");
    assert!(
        text.lines().last().unwrap().starts_with("4 recording(s), "),
        "{text}"
    );
    // Per-episode folders one level too deep are named, with the fix.
    std::fs::create_dir_all(project.path().join("nested/ep0")).unwrap();
    std::fs::rename(
        project.path().join("bags/a_good"),
        project.path().join("nested/ep0/a_good"),
    )
    .unwrap();
    insta::assert_snapshot!(
        "user_bag_nested_folder",
        project.snapshot(&check_args("nested", &d435, &mapping, &robot))
    );
}

/// A native bag checked without a mapping gets its topics by type and the commands that lead to
/// one; the template it names, filled from the bag, reads it; the rig with the fingers merged
/// into `/joint_states` reaches `data.real_dataset` and `data.lerobot_export` through the
/// shipped mapping (its `gripper` fallback).
#[test]
fn a_mapping_template_reads_a_native_bag_and_lerobot_export_takes_the_mapping() {
    if !python_ready() {
        return;
    }
    let project = Project::new();
    write_bag(&project, "bags/demo_000", "merged_fingers");
    insta::assert_snapshot!(
        "user_bag_without_mapping",
        project.snapshot(&["episode", "check", "bags/demo_000"])
    );
    insta::assert_snapshot!(
        "user_bag_mapping_template",
        project.snapshot(&[
            "episode",
            "mapping-template",
            "bags/demo_000",
            "--out",
            "m.toml"
        ])
    );
    let robot = format!("{ROOT}/robots/fr3.urdf");
    let d435 = format!("{ROOT}/cameras/d435_third_person.toml");
    let output = project.run(&check_args("bags/demo_000", &d435, "m.toml", &robot));
    let text = crate::support::render(project.path(), &output);
    assert_eq!(output.status.code(), Some(0), "{text}");
    // The template is not written over.
    insta::assert_snapshot!(
        "user_bag_mapping_template_exists",
        project.snapshot(&[
            "episode",
            "mapping-template",
            "bags/demo_000",
            "--out",
            "m.toml"
        ])
    );
    let export = format!(
        r#"
[node.lerobot]
op = "data.lerobot_export"
in = {{ episodes = "bags.out", camera = "camera.out", mapping = "mapping.out", robot = "robot.out" }}
task = "cube_pad"
instruction = "{INSTRUCTION}"
"#
    );
    let node = dataset_node("bags");
    let built = build_in(project, &[node.as_str(), export.as_str()]);
    let bytes = built.bytes("real", "dataset");
    let dataset = TrainingDataset::from_bytes(&bytes, Path::new("dataset")).unwrap();
    assert_eq!(dataset.info.episode_ids, vec!["demo_000".to_string()]);
    let stats = dataset.info.action_stats.as_ref().unwrap();
    assert_eq!((stats.min[6], stats.max[6]), (0.0, 1.0), "{stats:?}");
    let lerobot = built.path("lerobot", "dataset");
    assert!(
        lerobot.join("meta/info.json").is_file(),
        "{}",
        lerobot.display()
    );
}
