//! The dataset written from synthetic episodes: its records decode to the episodes' steps, the
//! shards roll, the bytes are the same each time, and bad options name the fix.

use super::example::Feature;
use super::example::decode::decode_example;
use super::features::{FeatureShape, feature_specs};
use super::tfrecord::read_records;
use super::*;
use crate::episode::Episode;
use crate::episode::synthetic::{SyntheticSpec, synthetic_episode};
use crate::image::RgbImage;
use std::collections::BTreeMap;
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
            e
        })
        .collect()
}

fn options() -> RldsOptions {
    RldsOptions {
        name: "gra_cube_pad_real".into(),
        version: "1.0.0".into(),
        image_size: None,
        horizon: 4,
        shard_mb: 256,
    }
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

/// The examples of every shard of a written dataset, in order.
fn examples(dir: &Path, summary: &RldsSummary) -> Vec<BTreeMap<String, Feature>> {
    let version = version_dir(dir, &options());
    let mut out = Vec::new();
    for (shard, count) in &summary.shards {
        let bytes = std::fs::read(version.join(shard)).unwrap();
        let records = read_records(&bytes).unwrap();
        assert_eq!(records.len(), *count);
        out.extend(records.iter().map(|r| decode_example(r).0));
    }
    out
}

fn floats(feature: &Feature) -> &[f32] {
    match feature {
        Feature::Float(v) => v,
        other => panic!("not floats: {other:?}"),
    }
}

fn ints(feature: &Feature) -> &[i64] {
    match feature {
        Feature::Int64(v) => v,
        other => panic!("not int64: {other:?}"),
    }
}

fn bytes(feature: &Feature) -> &[Vec<u8>] {
    match feature {
        Feature::Bytes(v) => v,
        other => panic!("not bytes: {other:?}"),
    }
}

#[test]
fn every_step_decodes_back_to_its_episode() {
    let original = episodes(3, 12);
    let dir = tempfile::tempdir().unwrap();
    let camera = original[0].camera.clone();
    let summary = write_rlds_dataset(dir.path(), &original, &camera, &options()).unwrap();
    assert_eq!((summary.episodes, summary.steps), (3, 36));
    assert_eq!(
        summary.shards,
        [(
            "gra_cube_pad_real-train.tfrecord-00000-of-00001".to_string(),
            3
        )]
    );
    let decoded = examples(dir.path(), &summary);
    let shape = FeatureShape {
        height: original[0].steps[0].image.height,
        width: original[0].steps[0].image.width,
        joints: 7,
        horizon: 4,
    };
    let names: Vec<String> = feature_specs(&shape).into_iter().map(|s| s.name).collect();
    for (episode, example) in original.iter().zip(&decoded) {
        assert_eq!(example.keys().cloned().collect::<Vec<_>>(), names);
        let n = episode.steps.len();
        let text = |s: &str| vec![s.as_bytes().to_vec()];
        assert_eq!(
            bytes(&example["episode_metadata/episode_id"]),
            text(&episode.meta.episode_id)
        );
        assert_eq!(
            ints(&example["episode_metadata/success"]),
            [episode.meta.success as i64]
        );
        let images = bytes(&example["steps/observation/image"]);
        let state = floats(&example["steps/observation/state"]);
        let joints = floats(&example["steps/observation/joint_state"]);
        let action = floats(&example["steps/action"]);
        for (t, step) in episode.steps.iter().enumerate() {
            assert_eq!(RgbImage::from_png(&images[t]).unwrap(), step.image);
            let want: Vec<f32> = step_state(step).iter().map(|&v| v as f32).collect();
            assert_eq!(&state[8 * t..8 * t + 8], want);
            let want: Vec<f32> = step.joint_positions_rad.iter().map(|&v| v as f32).collect();
            assert_eq!(&joints[7 * t..7 * t + 7], want);
            let want: Vec<f32> = step.action.iter().map(|&v| v as f32).collect();
            assert_eq!(&action[7 * t..7 * t + 7], want);
        }
        let mut last = vec![0; n];
        last[n - 1] = 1;
        let mut first = vec![0; n];
        first[0] = 1;
        assert_eq!(ints(&example["steps/is_first"]), first);
        assert_eq!(ints(&example["steps/is_last"]), last);
        assert_eq!(ints(&example["steps/is_terminal"]), last);
        let mut reward = vec![0.0; n];
        reward[n - 1] = if episode.meta.success { 1.0 } else { 0.0 };
        assert_eq!(floats(&example["steps/reward"]), reward);
        assert_eq!(floats(&example["steps/discount"]), vec![1.0; n]);
        assert_eq!(
            bytes(&example["steps/language_instruction"]),
            vec![episode.meta.instruction.as_bytes().to_vec(); n]
        );
        assert_eq!(floats(&example["steps/observation/waypoints"]).len(), 8 * n);
        assert_eq!(ints(&example["steps/observation/waypoints_valid"]).len(), n);
    }
    // The split's bytes are the examples' (TFDS's numBytes: without the framing).
    let version = version_dir(dir.path(), &options());
    let shard_len = std::fs::metadata(version.join(&summary.shards[0].0))
        .unwrap()
        .len();
    assert_eq!(summary.num_bytes + 3 * 16, shard_len);
    let info: serde_json::Value =
        serde_json::from_slice(&std::fs::read(version.join(DATASET_INFO_FILE)).unwrap()).unwrap();
    assert_eq!(info["splits"][0]["shardLengths"], serde_json::json!(["3"]));
    assert_eq!(info["splits"][0]["numBytes"], summary.num_bytes.to_string());
    assert_eq!(info["version"], "1.0.0");
}

#[test]
fn same_episodes_same_bytes_and_shards_roll_at_the_size() {
    let original = episodes(3, 8);
    let camera = original[0].camera.clone();
    let write = |options: &RldsOptions| {
        let dir = tempfile::tempdir().unwrap();
        let summary = write_rlds_dataset(dir.path(), &original, &camera, options).unwrap();
        (summary, files(dir.path()))
    };
    let (summary, first) = write(&options());
    assert_eq!(first, write(&options()).1);
    assert_eq!(first.len(), 3, "info, features, one shard");
    // One episode's record passes 1 MiB? No: each is a few KB, so a 1 MiB shard holds all;
    // a dataset whose episodes each fill a shard rolls one per episode.
    assert!(summary.num_bytes < 1024 * 1024);
    let big = episodes(3, 8)
        .into_iter()
        .map(|mut e| {
            for s in &mut e.steps {
                // Noise does not compress: about 3 × 600 × 600 bytes a frame.
                let mut state = 0x1234_5678u32;
                s.image = RgbImage::filled(600, 600, [0, 0, 0]);
                for b in &mut s.image.data {
                    state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    *b = (state >> 24) as u8;
                }
            }
            e
        })
        .collect::<Vec<_>>();
    let dir = tempfile::tempdir().unwrap();
    let options = RldsOptions {
        shard_mb: 1,
        ..options()
    };
    let summary = write_rlds_dataset(dir.path(), &big, &camera, &options).unwrap();
    let names: Vec<&str> = summary.shards.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "gra_cube_pad_real-train.tfrecord-00000-of-00003",
            "gra_cube_pad_real-train.tfrecord-00001-of-00003",
            "gra_cube_pad_real-train.tfrecord-00002-of-00003",
        ]
    );
    let listed: Vec<String> = files(dir.path())
        .into_iter()
        .map(|(p, _)| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert!(!listed.iter().any(|n| n.ends_with(".tmp")), "{listed:?}");
}

#[test]
fn frames_are_downscaled_to_the_image_size() {
    let original = episodes(1, 3);
    let camera = original[0].camera.clone();
    let dir = tempfile::tempdir().unwrap();
    let options = RldsOptions {
        image_size: Some((8, 6)),
        ..options()
    };
    let summary = write_rlds_dataset(dir.path(), &original, &camera, &options).unwrap();
    let example = &examples(dir.path(), &summary)[0];
    let image = RgbImage::from_png(&bytes(&example["steps/observation/image"])[2]).unwrap();
    let want = crate::episode::frame_resize::resize_area(&original[0].steps[2].image, 8, 6);
    assert_eq!(image, want);
    let features =
        std::fs::read_to_string(version_dir(dir.path(), &options).join(FEATURES_FILE)).unwrap();
    assert!(features.contains("\"6\",\n"), "{features}");
}

#[test]
fn bad_options_and_episodes_name_the_fix() {
    let original = episodes(2, 3);
    let camera = original[0].camera.clone();
    let dir = tempfile::tempdir().unwrap();
    let fails = |options: RldsOptions, episodes: &[Episode]| {
        write_rlds_dataset(dir.path(), episodes, &camera, &options).unwrap_err()
    };
    let e = fails(
        RldsOptions {
            name: "Gra-Real".into(),
            ..options()
        },
        &original,
    );
    assert_eq!(e.detail, "name: `Gra-Real` is not a TFDS dataset name");
    assert!(e.fix.contains("lower-case"), "{e}");
    let e = fails(
        RldsOptions {
            version: "1.0".into(),
            ..options()
        },
        &original,
    );
    assert!(e.fix.contains("1.0.0"), "{e}");
    let (w, h) = (
        original[0].steps[0].image.width,
        original[0].steps[0].image.height,
    );
    let e = fails(
        RldsOptions {
            image_size: Some((w + 1, h)),
            ..options()
        },
        &original,
    );
    assert!(e.detail.contains("larger than the recorded"), "{e}");
    let mut odd = original.clone();
    odd[1].steps[2].image = RgbImage::filled(w / 2, h, [0; 3]);
    let e = fails(options(), &odd);
    assert!(e.detail.starts_with("episode `ep-1` step 2: frame"), "{e}");
    assert!(fails(options(), &[]).detail.contains("no episode"));
}
