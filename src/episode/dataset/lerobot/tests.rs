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
    assert!(error.fix.contains("map its features"), "{error}");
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

/// The dataset LeRobot 0.7.1 itself wrote (`tests/fixtures/write_lerobot_foreign.py`): two
/// Franka episodes, DROID's gripper convention (1 closed), joint-velocity actions, no EE pose.
fn foreign_fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lerobot_foreign")
}

fn fr3() -> (crate::robot::Robot, String) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/fr3.urdf");
    let urdf = std::fs::read_to_string(path).unwrap();
    (crate::robot::Robot::from_urdf_str(&urdf).unwrap(), urdf)
}

fn d435() -> crate::camera::Camera {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("cameras/d435_third_person.toml");
    crate::camera::Camera::load(path).unwrap()
}

fn droid_mapping() -> FeatureMapping {
    let text = r#"
        image = "observation.images.front"
        gripper = { scale_m = -0.08, offset_m = 0.08 }
    "#;
    toml::from_str(text).unwrap()
}

/// `dir` read through `mapping` with the D435 camera, the FR3 (when `with_robot`) and task
/// `cube_pad`.
fn read_mapped(
    dir: &Path,
    mapping: &FeatureMapping,
    with_robot: bool,
    limit: Option<usize>,
) -> Result<Vec<Episode>, LeRobotError> {
    let (robot, urdf) = fr3();
    let camera = d435();
    let setup = MappedSetup {
        mapping,
        camera: &camera,
        robot: with_robot.then_some((&robot, urdf.as_str())),
        task: "cube_pad",
    };
    read_mapped_lerobot_dataset(dir, limit, &setup)
}

#[test]
fn a_dataset_lerobot_wrote_reads_through_a_mapping_with_fk_and_derived_actions() {
    let (robot, urdf) = fr3();
    let camera = d435();
    let episodes = read_mapped(&foreign_fixture(), &droid_mapping(), true, None).unwrap();
    let lengths: Vec<usize> = episodes.iter().map(|e| e.steps.len()).collect();
    assert_eq!(lengths, [14, 12]);
    let chain = robot.chain(robot.default_tip_link()).unwrap();
    // The script's READY, rounded as it writes it (not π/4 and π/2 exactly).
    #[allow(clippy::approx_constant)]
    let ready = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398];
    for (e, episode) in episodes.iter().enumerate() {
        let meta = &episode.meta;
        assert_eq!(meta.episode_id, format!("episode_{e:06}"));
        assert_eq!(meta.task, "cube_pad");
        assert!(meta.success);
        assert_eq!(episode.control_hz, 10.0);
        assert_eq!(episode.urdf.as_deref(), Some(urdf.as_str()));
        let n = episode.steps.len();
        for (k, step) in episode.steps.iter().enumerate() {
            assert_eq!(step.time_ns, k as u64 * 100_000_000, "the 10 Hz clock");
            // The script's joints, stored as float32.
            for (i, q) in step.joint_positions_rad.iter().enumerate() {
                let want = ready[i] + 0.15 * (0.2 * k as f64 + 0.5 * i as f64 + e as f64).sin();
                assert!(
                    (q - want).abs() < 1e-6,
                    "episode {e} step {k} joint {i}: {q}"
                );
            }
            // 0 (open) → 8 cm, 1 (closed) → 0.
            let want_width = if k < n / 2 { 0.08 } else { 0.0 };
            assert!((step.gripper_width_m - want_width).abs() < 1e-12);
            assert_eq!(step.ee_pose, chain.fk_unchecked(&step.joint_positions_rad));
            // The script's image: r = 4x + 9k, g = 5y + 60e, b = 2(x + y) + 3k (mod 256).
            let (x, y) = (5u32, 3u32);
            let pixel = step.image.get(x, y);
            let want_pixel = [
                ((x * 4 + k as u32 * 9) % 256) as u8,
                ((y * 5 + e as u32 * 60) % 256) as u8,
                (((x + y) * 2 + k as u32 * 3) % 256) as u8,
            ];
            assert_eq!(pixel, want_pixel);
        }
        // The actions: Δa of consecutive FK poses, open while the width is at its widest.
        let poses: Vec<_> = episode.steps.iter().map(|s| s.ee_pose).collect();
        let open: Vec<f64> = (0..n).map(|k| f64::from(u8::from(k < n / 2))).collect();
        let deltas = crate::geometry::actions::delta_actions(&poses, &open);
        for (t, delta) in deltas.iter().enumerate() {
            assert_eq!(&episode.steps[t].action, delta);
        }
        assert_eq!(
            episode.steps[n - 1].action,
            [0.0; 7],
            "the last step holds, closed"
        );
    }
    // The instructions are LeRobot's task texts.
    assert_eq!(episodes[0].meta.instruction, "pick up the red cube");
    assert_eq!(episodes[1].meta.instruction, "put the cube on the pad");
    // They make training rows.
    let params = RealDatasetParams {
        image_width: 16,
        image_height: 12,
        ..Default::default()
    };
    let rows = build_real_dataset(&episodes, &camera, &params, None).unwrap();
    assert_eq!(rows.info.episode_ids, ["episode_000000", "episode_000001"]);
    assert!(rows.len() > 20, "{} rows", rows.len());
    // The first episode only.
    let one = read_mapped(&foreign_fixture(), &droid_mapping(), true, Some(1)).unwrap();
    assert_eq!(one, episodes[..1]);
}

#[test]
fn a_mapped_read_of_an_export_gives_its_steps_back() {
    let original = episodes(2, 20);
    let dir = tempfile::tempdir().unwrap();
    export(dir.path(), &original, &ExportOptions::default());
    std::fs::remove_file(dir.path().join(EXTRA_PATH)).unwrap();
    // Without gra-repro's metadata the plain reader says what to do.
    let error = read_lerobot_dataset(dir.path(), None).unwrap_err();
    assert!(error.fix.contains("`features`"), "{error}");
    let joints = original[0].steps[0].joint_positions_rad.len();
    let mapping = FeatureMapping::gra_layout("third_person", joints + 1);
    let camera = original[0].camera.clone();
    let setup = MappedSetup {
        mapping: &mapping,
        camera: &camera,
        robot: None,
        task: "t",
    };
    let read = read_mapped_lerobot_dataset(dir.path(), None, &setup).unwrap();
    for (got, want) in read.iter().zip(&original) {
        assert_eq!(got.steps, want.steps);
        assert_eq!(got.meta.instruction, want.meta.instruction);
    }
}

#[test]
fn a_mapping_that_does_not_fit_the_dataset_is_refused_with_the_fix() {
    let read = |mapping: &FeatureMapping, with_robot: bool| {
        read_mapped(&foreign_fixture(), mapping, with_robot, None).unwrap_err()
    };
    let mut wrong_image = droid_mapping();
    wrong_image.image = "observation.images.wrist".into();
    let error = read(&wrong_image, true);
    assert!(
        error.detail.contains("no feature `observation.images.wrist` (features: observation.images.front, observation.state, action,"),
        "{error}"
    );
    // Without an EE pose feature FK needs the robot.
    let error = read(&droid_mapping(), false);
    assert!(error.fix.contains("input `robot`"), "{error}");
    // Joints the URDF chain does not have.
    let mut six = droid_mapping();
    six.joints = Some(6);
    let error = read(&six, true);
    assert!(
        error.detail.contains("`joints = 6`, but the robot's chain"),
        "{error}"
    );
    // The action feature is joint velocities and a gripper target, 8 values: not Δa.
    let mut velocities = droid_mapping();
    velocities.action = Some("action".into());
    let error = read(&velocities, true);
    assert!(
        error
            .detail
            .contains("feature `action` is float32 [8], not float64 or float32 [7]"),
        "{error}"
    );
    // A gripper index past the state vector.
    let mut past = droid_mapping();
    past.gripper.index = Some(8);
    let error = read(&past, true);
    assert!(
        error
            .detail
            .contains("holds 8 values: not 7 arm joints and a gripper value at index 8"),
        "{error}"
    );
}

/// Every file of `from` copied under `to`, but those for which `skip` holds.
fn copy_tree(from: &Path, to: &Path, skip: impl Fn(&Path) -> bool) {
    for (relative, bytes) in files(from) {
        if skip(&relative) {
            continue;
        }
        std::fs::create_dir_all(to.join(&relative).parent().unwrap()).unwrap();
        std::fs::write(to.join(&relative), bytes).unwrap();
    }
}

#[test]
fn a_video_feature_without_its_file_or_in_gra_repros_layout_is_refused_with_the_fix() {
    let video_fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lerobot_foreign_video");
    let dir = tempfile::tempdir().unwrap();
    copy_tree(&video_fixture, dir.path(), |p| p.starts_with("videos"));
    let error = read_mapped(dir.path(), &droid_mapping(), true, None).unwrap_err();
    assert!(
        error
            .file
            .ends_with("videos/observation.images.front/chunk-000/file-000.mp4"),
        "{error}"
    );
    assert!(error.fix.contains("`videos/` included"), "{error}");
    // gra-repro's own layout holds images: a video there is not its layout.
    let export_dir = tempfile::tempdir().unwrap();
    export(
        export_dir.path(),
        &episodes(1, 6),
        &ExportOptions::default(),
    );
    let info = export_dir.path().join(INFO_PATH);
    let text = std::fs::read_to_string(&info).unwrap();
    std::fs::write(&info, text.replacen("\"image\"", "\"video\"", 1)).unwrap();
    let error = read_lerobot_dataset(export_dir.path(), None).unwrap_err();
    assert!(error.detail.contains("is a `video`"), "{error}");
    assert!(error.fix.contains("`features` mapping"), "{error}");
}

/// Whether `ffmpeg` runs; CI (`GRA_REPRO_FFMPEG_TESTS=1`) makes its absence a failure.
fn ffmpeg_ready() -> bool {
    let found = video::ffmpeg_runs();
    if !found {
        assert!(
            std::env::var("GRA_REPRO_FFMPEG_TESTS").as_deref() != Ok("1"),
            "GRA_REPRO_FFMPEG_TESTS=1 but ffmpeg does not run"
        );
        eprintln!("skipped: ffmpeg is not installed");
    }
    found
}

#[test]
fn a_video_dataset_lerobot_wrote_reads_as_its_image_twin() {
    if !ffmpeg_ready() {
        return;
    }
    let video_fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lerobot_foreign_video");
    let from_video = read_mapped(&video_fixture, &droid_mapping(), true, None).unwrap();
    let from_images = read_mapped(&foreign_fixture(), &droid_mapping(), true, None).unwrap();
    assert_eq!(from_video.len(), from_images.len());
    let mut worst = 0.0f64;
    for (v, i) in from_video.iter().zip(&from_images) {
        assert_eq!(v.meta, i.meta);
        assert_eq!(v.steps.len(), i.steps.len());
        for (sv, si) in v.steps.iter().zip(&i.steps) {
            // Everything but the frame is the same; the frame is the AV1 (crf 30) copy.
            assert_eq!(
                (sv.time_ns, &sv.joint_positions_rad),
                (si.time_ns, &si.joint_positions_rad)
            );
            assert_eq!(
                (sv.ee_pose, sv.gripper_width_m, sv.action),
                (si.ee_pose, si.gripper_width_m, si.action)
            );
            assert_eq!((sv.image.width, sv.image.height), (64, 48));
            let error: f64 = (sv.image.data.iter().zip(&si.image.data))
                .map(|(&a, &b)| f64::from(a.abs_diff(b)))
                .sum::<f64>()
                / sv.image.data.len() as f64;
            worst = worst.max(error);
        }
    }
    eprintln!("worst mean absolute frame error {worst:.2}");
    assert!(worst < 20.0, "worst mean absolute error {worst}");
    // The same frames again: the decode is deterministic.
    let again = read_mapped(&video_fixture, &droid_mapping(), true, Some(1)).unwrap();
    assert_eq!(again, from_video[..1]);
}
