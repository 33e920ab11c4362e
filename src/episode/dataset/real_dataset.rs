//! Builds the real training dataset from teleoperation episodes and the calibrated camera.
//! One sample per chunk start t (see `action_chunks` for the tail rule; idle steps start none,
//! see [`is_idle_step`]) with: the frame at t
//! resized to the model resolution, the instruction id, the normalized chunk of L actions
//! starting at t, the K future waypoints y^r_t = (p_{t+1} … p_{t+K}) — the recorded EE
//! positions projected through the camera by the one waypoint function
//! (`geometry::waypoints_from_normalized`), the last step repeated past the end (the arm rests
//! there), the current EE position (normalized image coordinates) and the robot state at t
//! (`proprio`).

use super::action_chunks::{ChunkParams, chunk_starts, episode_delta_actions, normalized_chunk};
use super::action_normalization::{ActionStats, NormalizationParams};
use super::proprio::{PROPRIO_DIM, proprio_vector};
use super::training_dataset::{DatasetInfo, DatasetKind, RealDataset, TrainingDataset};
use crate::camera::Camera;
use crate::episode::Episode;
use crate::episode::error::EpisodeError;
use crate::geometry::{
    DEFAULT_HORIZON, ImagePath, Waypoints, project_path, waypoints_from_normalized,
};
use crate::image::RgbImage;
use nalgebra::Point3;

/// How episodes become training rows: the row parameters of `data.real_dataset` and
/// `data.lerobot_dataset`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RealDatasetParams {
    /// Model input width in pixels (default 96).
    pub image_width: u32,
    /// Model input height in pixels (default 96).
    pub image_height: u32,
    /// Waypoint horizon K (default 8, the paper's).
    pub horizon: usize,
    /// Chunk length L (default 24) and tail rule (default `pad_neutral`; OFT's `drop` would cut
    /// the release out of episodes that stop when the task is done, as the simulated teleop's do).
    pub chunk: ChunkParams,
    /// Gripper handling (default `normalized`: all 7 dims in [-1, 1], the paper's).
    pub normalization: NormalizationParams,
    /// No sample starts at an idle step (default true): one where the arm does not move, the
    /// gripper command repeats the previous one and the fingers stay still. These are the
    /// operator's pauses and waits; OpenVLA filters the same "no-op" transitions out of its
    /// LIBERO data before OFT trains on it (`regenerate_libero_dataset.py`). Kept, they teach
    /// a policy executed one action at a time to stand still where the operator paused: the
    /// state does not change, so neither does the prediction. Idle steps still appear inside
    /// the chunks of the samples before them.
    pub skip_idle: bool,
}

impl Default for RealDatasetParams {
    fn default() -> Self {
        Self {
            image_width: 96,
            image_height: 96,
            horizon: DEFAULT_HORIZON,
            chunk: ChunkParams::default(),
            normalization: NormalizationParams::default(),
            skip_idle: true,
        }
    }
}

/// Below these the arm counts as still: 0.1 mm (the scripted operator's command noise alone is
/// up to 1 mm per axis) and 1 mrad per step.
const IDLE_TRANSLATION_M: f64 = 1e-4;
const IDLE_ROTATION_RAD: f64 = 1e-3;

/// Whether transition `t` of `episode` (raw delta actions `actions`) is idle: no motion, the
/// same gripper command as the transition before, and the fingers still.
pub fn is_idle_step(episode: &Episode, actions: &[[f64; 7]], t: usize) -> bool {
    let a = &actions[t];
    let translation = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let rotation = a[3].abs().max(a[4].abs()).max(a[5].abs());
    let same_command = t == 0 || actions[t - 1][6] == a[6];
    let fingers_still = match (episode.steps.get(t), episode.steps.get(t + 1)) {
        (Some(now), Some(next)) => (next.gripper_width_m - now.gripper_width_m).abs() < 1e-6,
        _ => true,
    };
    translation < IDLE_TRANSLATION_M
        && rotation < IDLE_ROTATION_RAD
        && same_command
        && fingers_still
}

pub(crate) fn check_resolution(
    width: u32,
    height: u32,
    horizon: usize,
) -> Result<(), EpisodeError> {
    if width == 0 || height == 0 || width > 4096 || height > 4096 {
        return Err(EpisodeError::BadParameter {
            name: "image_width/image_height",
            detail: format!("{width}×{height} is not a model input resolution (1…4096)"),
        });
    }
    if horizon == 0 {
        return Err(EpisodeError::BadParameter {
            name: "horizon",
            detail: "the waypoint horizon K must be at least 1".into(),
        });
    }
    Ok(())
}

/// The recorded EE path of `episode` in normalized image coordinates and its waypoints y^r.
fn episode_waypoints(
    camera: &Camera,
    episode: &Episode,
    horizon: usize,
) -> Result<(ImagePath, Waypoints), EpisodeError> {
    let positions: Vec<Point3<f64>> = (episode.steps.iter())
        .map(|step| step.ee_pose.translation.vector.into())
        .collect();
    let path = project_path(&positions, camera);
    let waypoints =
        waypoints_from_normalized(&path, horizon).map_err(|e| EpisodeError::BadParameter {
            name: "horizon",
            detail: e.to_string(),
        })?;
    Ok((path, waypoints))
}

/// The error for a sample at `step` whose EE, or one of its K future EE positions, has no image
/// position: it names the first such step.
fn not_in_front(
    episode: &Episode,
    path: &[Option<[f64; 2]>],
    step: usize,
    horizon: usize,
) -> EpisodeError {
    let last = path.len().saturating_sub(1);
    let bad = (0..=horizon)
        .map(|k| (step + k).min(last))
        .find(|&s| path[s].is_none())
        .unwrap_or(step);
    let p = episode.steps[bad].ee_pose.translation.vector;
    EpisodeError::BadParameter {
        name: "camera",
        detail: format!(
            "episode `{}` step {bad}: the EE at ({:.3}, {:.3}, {:.3}) m is not in front of the camera",
            episode.meta.episode_id, p.x, p.y, p.z
        ),
    }
}

/// Normalization statistics over all raw transitions of `episodes`.
pub fn episodes_action_stats(
    episodes: &[Episode],
    params: &NormalizationParams,
) -> Result<ActionStats, EpisodeError> {
    let all: Vec<[f64; 7]> = episodes.iter().flat_map(episode_delta_actions).collect();
    ActionStats::compute(&all, params)
}

/// Builds the dataset; statistics are computed over `episodes` unless given (e.g. a training
/// split's statistics applied to its validation split).
pub fn build_real_dataset(
    episodes: &[Episode],
    camera: &Camera,
    params: &RealDatasetParams,
    stats: Option<&ActionStats>,
) -> Result<RealDataset, EpisodeError> {
    check_resolution(params.image_width, params.image_height, params.horizon)?;
    let stats = match stats {
        Some(s) => s.clone(),
        None => episodes_action_stats(episodes, &params.normalization)?,
    };
    let mut dataset = TrainingDataset::empty(DatasetInfo {
        kind: DatasetKind::Real,
        image_width: params.image_width,
        image_height: params.image_height,
        chunk_length: params.chunk.length,
        horizon: params.horizon,
        camera_width: camera.width,
        camera_height: camera.height,
        proprio_dim: PROPRIO_DIM,
        instructions: Vec::new(),
        episode_ids: episodes.iter().map(|e| e.meta.episode_id.clone()).collect(),
        action_stats: Some(stats.clone()),
    });
    // (episode, step) of every sample, in episode then step order.
    let mut samples: Vec<(usize, usize)> = Vec::new();
    for (e, episode) in episodes.iter().enumerate() {
        let actions = episode_delta_actions(episode);
        let instruction = &episode.meta.instruction;
        let id = dataset.instruction_id_of(instruction);
        let (path, waypoints) = episode_waypoints(camera, episode, params.horizon)?;
        for t in chunk_starts(actions.len(), &params.chunk) {
            if params.skip_idle && is_idle_step(episode, &actions, t) {
                continue;
            }
            samples.push((e, t));
            let now = (path[t].filter(|_| waypoints.valid[t]))
                .ok_or_else(|| not_in_front(episode, &path, t, params.horizon))?;
            dataset.push_row(e, t, id, &waypoints.targets[t], now);
            for chunk_action in normalized_chunk(&actions, t, &params.chunk, &stats)? {
                dataset.actions.extend_from_slice(&chunk_action);
            }
            let step = &episode.steps[t];
            dataset
                .proprio
                .extend(proprio_vector(&step.ee_pose, step.gripper_width_m));
        }
    }
    let frames: Vec<&RgbImage> = samples
        .iter()
        .map(|&(e, t)| &episodes[e].steps[t].image)
        .collect();
    dataset.set_frames(&frames);
    Ok(dataset)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::dataset::action_chunks::TailRule;
    use crate::episode::dataset::frame_resize::resize_area;
    use crate::episode::synthetic::{SyntheticSpec, synthetic_episode};

    fn episodes() -> Vec<Episode> {
        (0..3)
            .map(|i| {
                synthetic_episode(&SyntheticSpec {
                    steps: 30,
                    seed: i,
                    episode_id: format!("ep-{i}"),
                    ..Default::default()
                })
            })
            .collect()
    }

    #[test]
    fn rows_hold_frame_chunk_waypoints_and_pixel() {
        let episodes = episodes();
        let camera = episodes[0].camera.clone();
        let params = RealDatasetParams {
            image_width: 16,
            image_height: 12,
            chunk: ChunkParams {
                length: 10,
                tail: TailRule::Drop,
            },
            ..Default::default()
        };
        let d = build_real_dataset(&episodes, &camera, &params, None).unwrap();
        // 29 transitions per episode, L = 10: starts 0..=19, 20 per episode.
        assert_eq!(d.len(), 60);
        assert_eq!(
            d.info.instructions,
            vec!["put the cube on the pad".to_string()]
        );
        let i = 20 + 5; // episode 1, step 5
        assert_eq!((d.episode_index[i], d.step_index[i]), (1, 5));
        assert_eq!(
            d.frame(i),
            resize_area(&episodes[1].steps[5].image, 16, 12)
                .data
                .as_slice()
        );
        let stats = d.info.action_stats.as_ref().unwrap();
        let actions = episode_delta_actions(&episodes[1]);
        let chunk = d.action_chunk(i);
        for j in 0..10 {
            let want = stats.normalize(&actions[5 + j]);
            for k in 0..7 {
                assert_eq!(chunk[j * 7 + k], want[k] as f32);
            }
        }
        assert!(chunk.iter().all(|v| (-1.0..=1.0).contains(v)));
        // y^r: K = 8 future EE positions projected; the first is step 6's pixel.
        let pixel = |step: usize| {
            let p = episodes[1].steps[step].ee_pose.translation.vector;
            camera.project_pixel(&p.into()).coordinates().unwrap()
        };
        let px6 = pixel(6);
        let w = d.sample_waypoints(i);
        assert_eq!(w.len(), 16);
        assert!((w[0] as f64 - (px6[0] + 0.5) / camera.width as f64).abs() < 1e-6);
        assert!((w[1] as f64 - (px6[1] + 0.5) / camera.height as f64).abs() < 1e-6);
        let px5 = pixel(5);
        let now = crate::camera::pixel_to_normalized(px5, camera.width, camera.height);
        assert_eq!(&d.ee_normalized[2 * i..2 * i + 2], &now.map(|x| x as f32));
        // The synthetic frames draw the EE disc at its projection: the pixel there is red.
        let frame = &episodes[1].steps[5].image;
        assert_eq!(
            frame.get(px5[0].round() as u32, px5[1].round() as u32),
            [220, 40, 30]
        );
    }

    #[test]
    fn no_row_starts_at_an_idle_step() {
        let mut episodes = episodes();
        // The operator pauses for two steps at step 10: the same pose, fingers and command.
        let pause = episodes[0].steps[10].clone();
        episodes[0].steps.insert(10, pause.clone());
        episodes[0].steps.insert(10, pause);
        let camera = episodes[0].camera.clone();
        let params = RealDatasetParams {
            image_width: 8,
            image_height: 8,
            ..Default::default()
        };
        assert!(params.skip_idle);
        let skipped = build_real_dataset(&episodes, &camera, &params, None).unwrap();
        let kept = build_real_dataset(
            &episodes,
            &camera,
            &RealDatasetParams {
                skip_idle: false,
                ..params.clone()
            },
            None,
        )
        .unwrap();
        // 31 + 29 + 29 transitions, every one a row when idle steps are kept.
        assert_eq!(kept.len(), 89);
        assert_eq!(skipped.len(), 87);
        let starts: Vec<u32> = (0..skipped.len())
            .filter(|&i| skipped.episode_index[i] == 0)
            .map(|i| skipped.step_index[i])
            .collect();
        assert!(!starts.contains(&10) && !starts.contains(&11), "{starts:?}");
        assert!(starts.contains(&9) && starts.contains(&12));
        // The rows before the pause still see it inside their chunks, and both datasets share
        // the statistics of every transition.
        assert_eq!(skipped.info.action_stats, kept.info.action_stats);
        let actions = episode_delta_actions(&episodes[0]);
        assert!(is_idle_step(&episodes[0], &actions, 10));
        assert!(!is_idle_step(&episodes[0], &actions, 9));
    }

    #[test]
    fn padding_repeats_the_last_waypoint_and_bad_parameters_are_errors() {
        let episodes = episodes();
        let camera = episodes[0].camera.clone();
        let params = RealDatasetParams {
            image_width: 8,
            image_height: 8,
            chunk: ChunkParams {
                length: 24,
                tail: TailRule::PadNeutral,
            },
            ..Default::default()
        };
        let d = build_real_dataset(&episodes[..1], &camera, &params, None).unwrap();
        assert_eq!(d.len(), 29);
        let last = d.sample_waypoints(28);
        assert_eq!(
            &last[0..2],
            &last[14..16],
            "past the end the last position repeats"
        );
        let zero = RealDatasetParams {
            image_width: 0,
            ..params.clone()
        };
        assert!(build_real_dataset(&episodes, &camera, &zero, None).is_err());
    }
}
