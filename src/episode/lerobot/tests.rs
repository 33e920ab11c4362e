//! Round trip, determinism, the training rows read back, and bad datasets.

use super::*;
use crate::episode::synthetic::{SyntheticSpec, synthetic_episode};
use crate::episode::{Episode, RealDatasetParams, build_real_dataset};
use std::path::{Path, PathBuf};

fn episodes(n: u64, steps: usize) -> Vec<Episode> {
    (0..n)
        .map(|i| {
            let mut e = synthetic_episode(&SyntheticSpec {
                steps,
                seed: i,
                episode_id: format!("ep-{i}"),
                noise_amplitude: 20,
                ..Default::default()
            });
            e.meta.success = i != 1;
            if i == 2 {
                e.meta.instruction = "put the cube on the other pad".into();
            }
            e.urdf = Some("<robot name=\"r\"/>".into());
            e
        })
        .collect()
}

fn export(dir: &Path, episodes: &[Episode], options: &ExportOptions) -> ExportSummary {
    let camera = episodes[0].camera.clone();
    write_lerobot_dataset(dir, episodes, &camera, options).unwrap()
}

/// Every file under `dir`, relative, with its bytes, sorted.
fn files(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let bytes = std::fs::read(&path).unwrap();
                out.push((path.strip_prefix(dir).unwrap().to_path_buf(), bytes));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn episodes_come_back_bit_for_bit_and_give_the_same_training_rows() {
    let original = episodes(3, 30);
    let dir = tempfile::tempdir().unwrap();
    let summary = export(dir.path(), &original, &ExportOptions::default());
    assert_eq!(
        (summary.episodes, summary.frames, summary.tasks),
        (3, 90, 2)
    );
    assert_eq!(summary.data_files, vec!["data/chunk-000/file-000.parquet"]);
    let read = read_lerobot_dataset(dir.path(), None).unwrap();
    assert_eq!(read.episodes, original);
    assert_eq!(read.waypoint_camera, original[0].camera);
    assert_eq!(read.info.fps, 10);
    // The training rows of data.real_dataset, from the episodes and from the dataset.
    let params = RealDatasetParams {
        image_width: 16,
        image_height: 12,
        ..Default::default()
    };
    let camera = &original[0].camera;
    let want = build_real_dataset(&original, camera, &params, None).unwrap();
    let got = build_real_dataset(&read.episodes, &read.waypoint_camera, &params, None).unwrap();
    assert_eq!(got.to_bytes(), want.to_bytes());
    // The first N episodes.
    let two = read_lerobot_dataset(dir.path(), Some(2)).unwrap();
    assert_eq!(two.episodes, original[..2]);
    let error = read_lerobot_dataset(dir.path(), Some(4)).unwrap_err();
    assert!(error.detail.contains("holds 3 episodes but 4"), "{error}");
}

#[test]
fn the_same_episodes_give_the_same_bytes() {
    let original = episodes(2, 12);
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    export(a.path(), &original, &ExportOptions::default());
    export(b.path(), &original, &ExportOptions::default());
    let (fa, fb) = (files(a.path()), files(b.path()));
    let names: Vec<String> = fa.iter().map(|(p, _)| p.display().to_string()).collect();
    assert_eq!(
        names,
        [
            "data/chunk-000/file-000.parquet",
            "meta/episodes/chunk-000/file-000.parquet",
            "meta/gra_repro.toml",
            "meta/info.json",
            "meta/stats.json",
            "meta/tasks.parquet",
        ]
    );
    assert_eq!(fa, fb);
    let data = a.path().join("data/chunk-000/file-000.parquet");
    let hf = parquet_files::key_value_of(&data, "huggingface").unwrap();
    assert!(
        hf.contains("\"observation.images.third_person\":{\"_type\":\"Image\"}"),
        "{hf}"
    );
}

#[test]
fn info_json_describes_lerobot_features() {
    let original = episodes(2, 12);
    let dir = tempfile::tempdir().unwrap();
    export(dir.path(), &original, &ExportOptions::default());
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(INFO_PATH)).unwrap())
            .unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["total_frames"], 24);
    assert_eq!(info["splits"]["train"], "0:2");
    assert_eq!(info["data_path"], DATA_PATH_TEMPLATE);
    let features = info["features"].as_object().unwrap();
    let image = &features["observation.images.third_person"];
    assert_eq!(image["dtype"], "image");
    assert_eq!(image["shape"], serde_json::json!([24, 32, 3]));
    assert_eq!(features[STATE]["shape"], serde_json::json!([8]));
    assert_eq!(features[STATE]["names"][7], "gripper_width_m");
    assert_eq!(features[WAYPOINTS]["shape"], serde_json::json!([16]));
    assert_eq!(features[ACTION]["names"][6], "gripper");
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(STATS_PATH)).unwrap())
            .unwrap();
    assert_eq!(stats[INDEX]["max"], serde_json::json!([23.0]));
    assert_eq!(stats[ACTION]["count"], serde_json::json!([24]));
}

#[test]
fn large_datasets_roll_over_to_new_data_files() {
    // 160×120 noisy frames are ~40 kB of PNG each: 30 frames per episode, about 1.2 MB.
    let original: Vec<Episode> = (0..3)
        .map(|i| {
            synthetic_episode(&SyntheticSpec {
                steps: 30,
                width: 160,
                height: 120,
                noise_amplitude: 120,
                seed: i,
                episode_id: format!("big-{i}"),
            })
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let options = ExportOptions {
        data_files_size_in_mb: 1,
        chunks_size: 2,
        ..Default::default()
    };
    let summary = export(dir.path(), &original, &options);
    assert_eq!(
        summary.data_files,
        [
            "data/chunk-000/file-000.parquet",
            "data/chunk-000/file-001.parquet",
            "data/chunk-001/file-000.parquet",
        ]
    );
    assert_eq!(
        read_lerobot_dataset(dir.path(), None).unwrap().episodes,
        original
    );
}

#[test]
fn bad_datasets_are_errors_that_name_the_file_and_the_fix() {
    let original = episodes(2, 12);
    let dir = tempfile::tempdir().unwrap();
    export(dir.path(), &original, &ExportOptions::default());
    let root = dir.path();
    let fails = |what: &str| read_lerobot_dataset(root, None).expect_err(what);

    // Not the dataset's root.
    let error = read_lerobot_dataset(&root.join("meta"), None).unwrap_err();
    assert!(error.file.ends_with("meta/meta/info.json"), "{error}");
    assert!(error.fix.contains("root folder"), "{error}");

    // An older LeRobot format.
    let info_path = root.join(INFO_PATH);
    let info = std::fs::read_to_string(&info_path).unwrap();
    std::fs::write(&info_path, info.replace("\"v3.0\"", "\"v2.1\"")).unwrap();
    let error = fails("v2.1");
    assert_eq!(error.file, info_path);
    assert!(error.detail.contains("`v2.1`, not `v3.0`"), "{error}");
    assert!(error.fix.contains("convert_dataset_v21_to_v30"), "{error}");
    std::fs::write(&info_path, &info).unwrap();

    // A truncated data file.
    let data = root.join("data/chunk-000/file-000.parquet");
    let bytes = std::fs::read(&data).unwrap();
    std::fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
    let error = fails("truncated");
    assert_eq!(error.file, data);
    assert!(
        error.detail.contains("is not a readable Parquet file"),
        "{error}"
    );
    assert!(error.fix.contains("truncated"), "{error}");
    std::fs::write(&data, &bytes).unwrap();

    // A dataset from elsewhere, without gra-repro's metadata.
    let extra = root.join(EXTRA_PATH);
    let text = std::fs::read_to_string(&extra).unwrap();
    std::fs::remove_file(&extra).unwrap();
    let error = fails("no extra");
    assert_eq!(error.file, extra);
    assert!(error.fix.contains("data.lerobot_export"), "{error}");
    std::fs::write(&extra, &text).unwrap();

    // Errors inside the store name the input.
    let error = LeRobotError::new(&data, "x", "y").within(root, "dataset");
    assert_eq!(
        error.file,
        Path::new("dataset/data/chunk-000/file-000.parquet")
    );
    assert_eq!(read_lerobot_dataset(root, None).unwrap().episodes, original);
}

#[test]
fn episodes_that_do_not_fit_one_feature_set_are_refused() {
    let mut original = episodes(2, 12);
    original[1].control_hz = 15.0;
    let dir = tempfile::tempdir().unwrap();
    let camera = original[0].camera.clone();
    let error = write_lerobot_dataset(dir.path(), &original, &camera, &ExportOptions::default())
        .unwrap_err();
    assert!(error.detail.contains("runs at 15 Hz"), "{error}");
    original[1].control_hz = 10.0;
    original[0].control_hz = 12.5;
    let error = write_lerobot_dataset(dir.path(), &original, &camera, &ExportOptions::default())
        .unwrap_err();
    assert!(error.fix.contains("integer"), "{error}");
}
