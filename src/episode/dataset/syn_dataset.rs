//! Builds the synthetic dataset from generated videos: frames resized to the model resolution,
//! waypoints y^s from the EE path the geometric path replayed (given per frame in normalized
//! image coordinates, `None` where it fell behind the camera) through the one waypoint function
//! `geometry::waypoints_from_normalized`, and optional pseudo-actions (IDM or retargeted deltas,
//! for the DreamGen- and MimicDreamer-style baselines) chunked and normalized like real
//! actions. A frame becomes a sample when it and its K future waypoints are known (the last
//! frame repeated past the end) and, with pseudo-actions, when it starts a chunk.

use super::action_chunks::{ChunkParams, chunk_starts, normalized_chunk};
use super::action_normalization::{ActionStats, NormalizationParams};
use super::real_dataset::check_resolution;
use super::training_dataset::{DatasetInfo, DatasetKind, SynDataset, TrainingDataset};
use crate::episode::error::EpisodeError;
use crate::geometry::{DEFAULT_HORIZON, waypoints_from_normalized};
use crate::image::RgbImage;

/// One generated video and what the geometric path derived from it.
#[derive(Clone, Debug, PartialEq)]
pub struct SynVideo {
    pub video_id: String,
    pub instruction: String,
    pub frames: Vec<RgbImage>,
    /// EE position per frame in normalized image coordinates, `None` where unknown.
    pub ee_normalized: Vec<Option<[f64; 2]>>,
    /// `frames.len() − 1` pseudo delta actions, if the method uses them.
    pub pseudo_actions: Option<Vec<[f64; 7]>>,
}

/// Parameters of `data.syn_dataset`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SynDatasetParams {
    /// Model input width (default 96).
    pub image_width: u32,
    /// Model input height (default 96).
    pub image_height: u32,
    /// Waypoint horizon K (default 8, the paper's).
    pub horizon: usize,
    /// Chunking of pseudo-actions (ignored without them).
    pub chunk: ChunkParams,
    pub normalization: NormalizationParams,
}

impl Default for SynDatasetParams {
    fn default() -> Self {
        Self {
            image_width: 96,
            image_height: 96,
            horizon: DEFAULT_HORIZON,
            chunk: ChunkParams::default(),
            normalization: NormalizationParams::default(),
        }
    }
}

fn bad_video(video: &SynVideo, detail: String) -> EpisodeError {
    EpisodeError::BadParameter {
        name: "videos",
        detail: format!("video `{}`: {detail}", video.video_id),
    }
}

/// Checks that the videos agree (pseudo-actions for all or none, one EE position per frame,
/// frames − 1 pseudo-actions, one frame size per video); returns whether they carry
/// pseudo-actions and the last video's frame size.
fn check_videos(videos: &[SynVideo]) -> Result<(bool, u32, u32), EpisodeError> {
    let with_actions = videos.first().is_some_and(|v| v.pseudo_actions.is_some());
    let (mut width, mut height) = (0, 0);
    for v in videos {
        if v.pseudo_actions.is_some() != with_actions {
            return Err(bad_video(
                v,
                "pseudo-actions must be given for all videos or none".into(),
            ));
        }
        if v.frames.is_empty() || v.ee_normalized.len() != v.frames.len() {
            return Err(bad_video(
                v,
                format!(
                    "{} frames and {} EE positions (need one per frame, ≥ 1)",
                    v.frames.len(),
                    v.ee_normalized.len()
                ),
            ));
        }
        if let Some(a) = &v.pseudo_actions
            && a.len() + 1 != v.frames.len()
        {
            return Err(bad_video(
                v,
                format!(
                    "{} pseudo-actions for {} frames (need frames − 1)",
                    a.len(),
                    v.frames.len()
                ),
            ));
        }
        (width, height) = (v.frames[0].width, v.frames[0].height);
        if v.frames
            .iter()
            .any(|f| (f.width, f.height) != (width, height))
        {
            return Err(bad_video(v, "frames of different sizes".into()));
        }
    }
    Ok((with_actions, width, height))
}

/// Builds the dataset. With pseudo-actions, every video must have them and statistics are
/// computed over all of them unless given.
pub fn build_syn_dataset(
    videos: &[SynVideo],
    params: &SynDatasetParams,
    stats: Option<&ActionStats>,
) -> Result<SynDataset, EpisodeError> {
    check_resolution(params.image_width, params.image_height, params.horizon)?;
    let (with_actions, width, height) = check_videos(videos)?;
    let stats = match (with_actions, stats) {
        (false, _) => None,
        (true, Some(s)) => Some(s.clone()),
        (true, None) => {
            let all: Vec<[f64; 7]> = videos
                .iter()
                .flat_map(|v| v.pseudo_actions.iter().flatten().copied())
                .collect();
            Some(ActionStats::compute(&all, &params.normalization)?)
        }
    };
    let mut dataset = TrainingDataset::empty(DatasetInfo {
        kind: DatasetKind::Synthetic,
        image_width: params.image_width,
        image_height: params.image_height,
        chunk_length: if with_actions { params.chunk.length } else { 0 },
        horizon: params.horizon,
        camera_width: width,
        camera_height: height,
        // Generated frames come with no robot state.
        proprio_dim: 0,
        instructions: Vec::new(),
        episode_ids: videos.iter().map(|v| v.video_id.clone()).collect(),
        action_stats: stats.clone(),
    });
    let mut samples: Vec<(usize, usize)> = Vec::new();
    for (e, video) in videos.iter().enumerate() {
        let id = dataset.instruction_id_of(&video.instruction);
        let waypoints = waypoints_from_normalized(&video.ee_normalized, params.horizon)
            .map_err(|e| bad_video(video, e.to_string()))?;
        let starts: Vec<usize> = match (&video.pseudo_actions, &stats) {
            (Some(actions), Some(_)) => chunk_starts(actions.len(), &params.chunk),
            _ => (0..video.frames.len()).collect(),
        };
        for t in starts {
            let Some(now) = video.ee_normalized[t].filter(|_| waypoints.valid[t]) else {
                continue;
            };
            samples.push((e, t));
            dataset.push_row(e, t, id, &waypoints.targets[t], now);
            if let (Some(actions), Some(stats)) = (&video.pseudo_actions, &stats) {
                for a in normalized_chunk(actions, t, &params.chunk, stats)? {
                    dataset.actions.extend_from_slice(&a);
                }
            }
        }
    }
    let frames: Vec<&RgbImage> = samples.iter().map(|&(e, t)| &videos[e].frames[t]).collect();
    dataset.set_frames(&frames);
    Ok(dataset)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn video(id: &str, frames: usize, with_actions: bool) -> SynVideo {
        SynVideo {
            video_id: id.into(),
            instruction: "put the cup on the coaster".into(),
            frames: (0..frames)
                .map(|k| RgbImage::filled(32, 24, [k as u8, 0, 0]))
                .collect(),
            ee_normalized: (0..frames)
                .map(|k| (k != 3).then(|| [(k as f64 + 0.5) / 32.0, 10.5 / 24.0]))
                .collect(),
            pseudo_actions: with_actions.then(|| {
                (0..frames - 1)
                    .map(|k| [k as f64 * 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
                    .collect()
            }),
        }
    }

    #[test]
    fn samples_skip_unknown_waypoints_and_hold_the_normalized_path() {
        let params = SynDatasetParams {
            image_width: 8,
            image_height: 6,
            horizon: 2,
            ..Default::default()
        };
        let d = build_syn_dataset(&[video("v0", 10, false)], &params, None).unwrap();
        // Frame 3 unknown: frames 1, 2 (need 3 in their horizon) and 3 itself are skipped.
        assert_eq!(d.step_index, vec![0, 4, 5, 6, 7, 8, 9]);
        assert_eq!(d.info.chunk_length, 0);
        assert!(d.actions.is_empty() && d.info.action_stats.is_none());
        // Sample at frame 4: waypoints are frames 5 and 6 → ((5.5)/32, 10.5/24), ((6.5)/32, …).
        let w = d.sample_waypoints(1);
        assert_eq!(w, &[5.5 / 32.0, 10.5 / 24.0, 6.5 / 32.0, 10.5 / 24.0]);
        assert_eq!(&d.ee_normalized[2..4], &[4.5 / 32.0, 10.5 / 24.0]);
        assert_eq!(d.frame(1)[0], 4);
        // The last frame repeats past the end.
        assert_eq!(&d.sample_waypoints(6)[..2], &d.sample_waypoints(6)[2..]);
    }

    #[test]
    fn pseudo_actions_are_chunked_and_mismatches_are_errors() {
        let params = SynDatasetParams {
            image_width: 8,
            image_height: 6,
            horizon: 2,
            chunk: ChunkParams {
                length: 4,
                tail: crate::episode::dataset::action_chunks::TailRule::Drop,
            },
            ..Default::default()
        };
        let d = build_syn_dataset(&[video("v0", 12, true)], &params, None).unwrap();
        // 11 pseudo-actions, L = 4: starts 0..=7; 1, 2, 3 lack waypoints.
        assert_eq!(d.step_index, vec![0, 4, 5, 6, 7]);
        assert_eq!(d.action_chunk(0).len(), 28);
        assert!(
            build_syn_dataset(
                &[video("a", 12, true), video("b", 12, false)],
                &params,
                None
            )
            .is_err()
        );
        let mut short = video("c", 12, true);
        short.pseudo_actions.as_mut().unwrap().pop();
        assert!(build_syn_dataset(&[short], &params, None).is_err());
    }
}
