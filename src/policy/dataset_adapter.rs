//! Adapters between the episode module's training datasets (`crate::episode::TrainingDataset`,
//! docs/formats.md §3) and the policy's data interface: rows → [`TrainingSample`]s, runs of
//! consecutive rows → [`IdmEpisode`]s, IDM pseudo-actions → a pseudo-labelled synthetic dataset,
//! and re-normalization of action chunks from one set of statistics to another.
//!
//! Units: dataset frames are RGB8 at the dataset's resolution and are area-resized to the
//! model's when the two differ; waypoints and the current EE position stay in normalized image
//! coordinates; actions stay normalized with the dataset's statistics (bounds_q99). No state,
//! no I/O.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::error::{PolicyError, Result};
use super::idm::{IdmEpisode, IdmModel};
use super::sample::{PolicyDataset, TrainingSample};
use crate::episode::action_chunks::neutral_action;
use crate::episode::action_normalization::ACTION_DIM;
use crate::episode::frame_resize::resize_area;
use crate::episode::{ActionStats, TailRule, TrainingDataset};
use crate::image::RgbImage;

/// What h_2D regresses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum AuxTarget {
    /// GRA: the K future EE waypoints, 2K normalized image coordinates.
    #[default]
    Waypoints,
    /// The no-geometric-path ablation: the first K normalized delta actions of the row's chunk
    /// (K × 7 values, step-major): retargeted actions on generated frames, recorded ones on
    /// real frames.
    DeltaActions,
}

impl AuxTarget {
    /// Width of the target for a dataset of horizon `k`.
    pub fn width(self, k: usize) -> usize {
        match self {
            AuxTarget::Waypoints => 2 * k,
            AuxTarget::DeltaActions => ACTION_DIM * k,
        }
    }
}

/// How dataset rows become samples.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleOptions {
    /// The model's input resolution.
    pub image_width_px: u32,
    pub image_height_px: u32,
    /// The aux target to fill, if any.
    pub aux_target: Option<AuxTarget>,
    /// Whether to fill the action chunk (the dataset must have actions).
    pub actions: bool,
}

/// The frame of row `i` at `width`×`height`.
pub fn row_image(dataset: &TrainingDataset, i: usize, width: u32, height: u32) -> RgbImage {
    let image = RgbImage {
        width: dataset.info.image_width,
        height: dataset.info.image_height,
        data: dataset.frame(i).to_vec(),
    };
    if (image.width, image.height) == (width, height) {
        image
    } else {
        resize_area(&image, width, height)
    }
}

/// The current EE position of row `i` in normalized image coordinates.
pub fn row_ee_normalized(dataset: &TrainingDataset, i: usize) -> [f32; 2] {
    [
        dataset.ee_normalized[2 * i],
        dataset.ee_normalized[2 * i + 1],
    ]
}

/// Every row of `dataset` as a training sample; `name` names the dataset in errors.
pub fn policy_dataset(
    dataset: &TrainingDataset,
    name: &'static str,
    options: &SampleOptions,
) -> Result<PolicyDataset> {
    let info = &dataset.info;
    let needs_actions = options.actions || options.aux_target == Some(AuxTarget::DeltaActions);
    if needs_actions && info.chunk_length == 0 {
        return Err(PolicyError::Dataset {
            name,
            message: "has no action chunks; build it with actions (real episodes, or \
                      pseudo-actions for a synthetic one)"
                .into(),
        });
    }
    if options.aux_target == Some(AuxTarget::DeltaActions) && info.chunk_length < info.horizon {
        return Err(PolicyError::Dataset {
            name,
            message: format!(
                "its chunks have {} actions, fewer than the horizon K = {} the delta-action \
                 target needs",
                info.chunk_length, info.horizon
            ),
        });
    }
    let mut samples = Vec::with_capacity(dataset.len());
    for i in 0..dataset.len() {
        let instruction = info
            .instructions
            .get(dataset.instruction_id[i] as usize)
            .cloned()
            .unwrap_or_default();
        let aux_target = options.aux_target.map(|target| match target {
            AuxTarget::Waypoints => dataset.sample_waypoints(i).to_vec(),
            AuxTarget::DeltaActions => {
                dataset.action_chunk(i)[..info.horizon * ACTION_DIM].to_vec()
            }
        });
        samples.push(TrainingSample {
            image: row_image(dataset, i, options.image_width_px, options.image_height_px),
            instruction,
            action_chunk: options.actions.then(|| dataset.action_chunk(i).to_vec()),
            aux_target,
            ee_normalized: Some(row_ee_normalized(dataset, i)),
            proprio: (info.proprio_dim > 0).then(|| dataset.sample_proprio(i).to_vec()),
        });
    }
    Ok(PolicyDataset::new(samples))
}

/// Rows grouped into runs of consecutive steps of one episode: `(episode, row indices)` in
/// dataset order. A gap in the step indices starts a new run.
pub fn consecutive_runs(dataset: &TrainingDataset) -> Vec<(u32, Vec<usize>)> {
    let mut order: Vec<usize> = (0..dataset.len()).collect();
    order.sort_by_key(|&i| (dataset.episode_index[i], dataset.step_index[i]));
    let mut runs: Vec<(u32, Vec<usize>)> = Vec::new();
    for i in order {
        let episode = dataset.episode_index[i];
        match runs.last_mut() {
            Some((e, rows))
                if *e == episode
                    && rows
                        .last()
                        .is_some_and(|&r| dataset.step_index[r] + 1 == dataset.step_index[i]) =>
            {
                rows.push(i)
            }
            _ => runs.push((episode, vec![i])),
        }
    }
    runs
}

/// IDM episodes of a real dataset: each run of consecutive rows gives its frames and, between
/// frame t and t + 1, the first (normalized) action of row t's chunk, the command that moved
/// the robot from one frame to the next. Runs of one row are skipped.
pub fn idm_episodes(dataset: &TrainingDataset, width: u32, height: u32) -> Result<Vec<IdmEpisode>> {
    if dataset.info.chunk_length == 0 {
        return Err(PolicyError::Dataset {
            name: "real",
            message: "has no actions; the IDM learns from recorded actions".into(),
        });
    }
    Ok(consecutive_runs(dataset)
        .into_iter()
        .filter(|(_, rows)| rows.len() >= 2)
        .map(|(episode, rows)| IdmEpisode {
            episode,
            frames: rows
                .iter()
                .map(|&i| row_image(dataset, i, width, height))
                .collect(),
            actions: rows[..rows.len() - 1]
                .iter()
                .map(|&i| {
                    let a = &dataset.action_chunk(i)[..ACTION_DIM];
                    [a[0], a[1], a[2], a[3], a[4], a[5], a[6]]
                })
                .collect(),
        })
        .collect())
}

/// The synthetic dataset with IDM pseudo-actions: per run of consecutive frames the IDM labels
/// each consecutive pair, and every frame with a label after it becomes a row with the chunk
/// of `chunk_length` labels from there. `tail` says what happens near the end of a run, as for
/// the real data: `pad_neutral` fills the chunk with the neutral action (no motion, the last
/// gripper command held; it needs `stats`), `drop` keeps only rows with a whole chunk (OFT's
/// rule). Actions are in the normalized space of the IDM's training data (`stats`, recorded in
/// the result) and clipped to [-1, 1].
pub fn pseudo_label(
    synthetic: &TrainingDataset,
    idm: &IdmModel,
    chunk_length: usize,
    tail: TailRule,
    stats: Option<&ActionStats>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<TrainingDataset> {
    if chunk_length == 0 {
        return Err(PolicyError::InvalidConfig {
            field: "chunk_length",
            message: "must be at least 1".into(),
        });
    }
    let config = idm.encoder().config();
    let (width, height) = (config.image_width_px, config.image_height_px);
    let runs = consecutive_runs(synthetic);
    let mut keep: Vec<(usize, Vec<f32>)> = Vec::new();
    for (done, (_, rows)) in runs.iter().enumerate() {
        let frames: Vec<RgbImage> = rows
            .iter()
            .map(|&i| row_image(synthetic, i, width, height))
            .collect();
        let mut actions = idm.pseudo_label(&frames)?;
        for action in &mut actions {
            for value in action.iter_mut() {
                *value = value.clamp(-1.0, 1.0);
            }
        }
        let starts = match tail {
            TailRule::Drop => actions.len().saturating_sub(chunk_length - 1),
            TailRule::PadNeutral => actions.len(),
        };
        let neutral = match (tail, actions.last(), stats) {
            (TailRule::PadNeutral, Some(last), Some(stats)) => {
                let raw = stats.unnormalize(&std::array::from_fn(|d| f64::from(last[d])));
                Some(stats.normalize(&neutral_action(&raw)).map(|v| v as f32))
            }
            (TailRule::PadNeutral, Some(_), None) => {
                return Err(PolicyError::Dataset {
                    name: "idm",
                    message: "has no action statistics, so the neutral action that pads a \
                              chunk past the end of a video is unknown; use `tail = \"drop\"`"
                        .into(),
                });
            }
            _ => None,
        };
        for (start, &row) in rows.iter().enumerate().take(starts) {
            let chunk: Vec<f32> = (start..start + chunk_length)
                .flat_map(|k| {
                    actions
                        .get(k)
                        .copied()
                        .or(neutral)
                        .expect("drop keeps whole chunks; pad has its neutral action")
                })
                .collect();
            keep.push((row, chunk));
        }
        progress(done + 1, runs.len());
    }
    if keep.is_empty() {
        return Err(PolicyError::Dataset {
            name: "syn",
            message: format!(
                "no run of consecutive frames long enough to label (2 frames; more than \
                 {chunk_length} with `tail = drop`); give longer videos or lower `chunk_length`"
            ),
        });
    }
    keep.sort_by_key(|(row, _)| *row);
    let rows: Vec<usize> = keep.iter().map(|(row, _)| *row).collect();
    let mut out = synthetic.select(&rows);
    out.info.chunk_length = chunk_length;
    out.info.action_stats = stats.cloned();
    out.actions = keep.into_iter().flat_map(|(_, chunk)| chunk).collect();
    Ok(out)
}

/// Re-expresses the dataset's action chunks, normalized with its own statistics, in the
/// normalized space of `target` (un-normalize, then normalize): cotraining mixes chunks of two
/// datasets only when the same number means the same motion. No-op when the statistics agree
/// or the dataset has none.
pub fn renormalize_actions(dataset: &mut TrainingDataset, target: &ActionStats) {
    let Some(source) = dataset.info.action_stats.clone() else {
        return;
    };
    if &source == target {
        return;
    }
    for action in dataset.actions.chunks_exact_mut(ACTION_DIM) {
        let normalized: [f64; ACTION_DIM] = std::array::from_fn(|d| f64::from(action[d]));
        let raw = source.unnormalize(&normalized);
        let again = target.normalize(&raw);
        for d in 0..ACTION_DIM {
            action[d] = again[d] as f32;
        }
    }
    dataset.info.action_stats = Some(target.clone());
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::{DatasetInfo, DatasetKind, NormalizationParams};

    /// Two episodes, steps 0..3 and 0..2 with a gap (step 2 missing in the second), 4×4 frames
    /// whose red channel is the row index, chunks of L = 2 whose dx is row + 0.01·step.
    fn dataset() -> TrainingDataset {
        let actions: Vec<[f64; 7]> = (0..10)
            .map(|i| [i as f64 * 0.01, 0.0, 0.0, 0.0, 0.0, 0.0, (i % 2) as f64])
            .collect();
        let stats = ActionStats::compute(&actions, &NormalizationParams::default()).unwrap();
        let mut d = TrainingDataset::empty(DatasetInfo {
            kind: DatasetKind::Real,
            image_width: 4,
            image_height: 4,
            chunk_length: 2,
            horizon: 1,
            camera_width: 100,
            camera_height: 50,
            proprio_dim: 0,
            instructions: vec!["put the cube on the pad".into()],
            episode_ids: vec!["a".into(), "b".into()],
            action_stats: Some(stats),
        });
        let rows = [(0u32, 0u32), (0, 1), (0, 2), (1, 0), (1, 1), (1, 3)];
        let mut pixels = Vec::new();
        for (r, (e, s)) in rows.iter().enumerate() {
            d.episode_index.push(*e);
            d.step_index.push(*s);
            d.instruction_id.push(0);
            for _ in 0..16 {
                pixels.extend_from_slice(&[r as u8, 0, 0]);
            }
            for l in 0..2 {
                d.actions
                    .extend_from_slice(&[r as f32 + 0.01 * l as f32, 0., 0., 0., 0., 0., 1.]);
            }
            d.waypoints.extend_from_slice(&[0.25, 0.5]);
            d.ee_normalized.extend_from_slice(&[0.5, 0.5]);
        }
        d.pixels = pixels.into();
        d
    }

    #[test]
    fn rows_become_samples_with_the_requested_targets() {
        let d = dataset();
        let options = SampleOptions {
            image_width_px: 2,
            image_height_px: 2,
            aux_target: Some(AuxTarget::DeltaActions),
            actions: true,
        };
        let samples = policy_dataset(&d, "real", &options).unwrap();
        assert_eq!(samples.len(), 6);
        let s = &samples.samples[4];
        assert_eq!((s.image.width, s.image.height), (2, 2));
        assert_eq!(s.image.data[0], 4);
        assert_eq!(s.instruction, "put the cube on the pad");
        assert_eq!(s.action_chunk.as_ref().unwrap().len(), 14);
        // K = 1 step of 7 values, the first action of the chunk.
        assert_eq!(s.aux_target.as_ref().unwrap()[0], 4.0);
        assert_eq!(s.aux_target.as_ref().unwrap().len(), 7);
        assert_eq!(s.ee_normalized, Some([0.5, 0.5]));
        let options = SampleOptions {
            aux_target: Some(AuxTarget::Waypoints),
            actions: false,
            ..options
        };
        let samples = policy_dataset(&d, "real", &options).unwrap();
        assert_eq!(samples.samples[0].aux_target, Some(vec![0.25, 0.5]));
        assert_eq!(samples.samples[0].action_chunk, None);
    }

    #[test]
    fn idm_episodes_follow_consecutive_steps_and_take_the_first_action() {
        let d = dataset();
        let runs = consecutive_runs(&d);
        let rows: Vec<Vec<usize>> = runs.iter().map(|(_, r)| r.clone()).collect();
        assert_eq!(rows, vec![vec![0, 1, 2], vec![3, 4], vec![5]]);
        let episodes = idm_episodes(&d, 4, 4).unwrap();
        assert_eq!(episodes.len(), 2);
        assert_eq!(episodes[0].frames.len(), 3);
        let first: Vec<f32> = episodes[0].actions.iter().map(|a| a[0]).collect();
        assert_eq!(first, vec![0.0, 1.0]);
        assert_eq!(episodes[1].actions.len(), 1);
        assert_eq!(episodes[1].frames[1].data[0], 4);
    }

    #[test]
    fn pseudo_labels_pad_the_end_of_a_video_or_drop_it() {
        let d = dataset();
        let stats = d.info.action_stats.clone().unwrap();
        let config = crate::policy::ModelConfig {
            image_width_px: 4,
            image_height_px: 4,
            patch_size_px: 4,
            vision_width: 16,
            lm_width: 16,
            vision_heads: 2,
            lm_heads: 2,
            ..crate::policy::ModelConfig::default()
        };
        let tokenizer =
            crate::policy::Tokenizer::from_instructions(["put the cube on the pad"], 64).unwrap();
        let encoder = crate::policy::PolicyModel::new(config, tokenizer, 0).unwrap();
        let idm_config = crate::policy::IdmConfig {
            epochs: 1,
            validation_fraction: 0.5,
            ..crate::policy::IdmConfig::default()
        };
        let (idm, _) = crate::policy::train_idm(
            &encoder,
            &idm_episodes(&d, 4, 4).unwrap(),
            &idm_config,
            &mut |_| {},
        )
        .unwrap();
        // Runs [0, 1, 2] and [3, 4] give 2 and 1 labels (row 5 stands alone); L = 2.
        let dropped =
            pseudo_label(&d, &idm, 2, TailRule::Drop, Some(&stats), &mut |_, _| {}).unwrap();
        assert_eq!(dropped.len(), 1);
        let padded = pseudo_label(
            &d,
            &idm,
            2,
            TailRule::PadNeutral,
            Some(&stats),
            &mut |_, _| {},
        )
        .unwrap();
        assert_eq!(padded.len(), 3);
        assert_eq!(padded.action_chunk(0), dropped.action_chunk(0));
        // Row 1's chunk: its own label, then no motion with that label's gripper held.
        let chunk = padded.action_chunk(1);
        let own: [f64; 7] = std::array::from_fn(|k| f64::from(chunk[k]));
        let mut still = [0.0; 7];
        still[6] = stats.unnormalize(&own)[6];
        let want = stats.normalize(&still);
        for k in 0..7 {
            assert_eq!(chunk[7 + k], want[k] as f32);
        }
        assert!(pseudo_label(&d, &idm, 2, TailRule::PadNeutral, None, &mut |_, _| {}).is_err());
    }

    #[test]
    fn renormalization_preserves_the_raw_motion() {
        let mut d = dataset();
        let source = d.info.action_stats.clone().unwrap();
        let wider: Vec<[f64; 7]> = (0..10)
            .map(|i| [i as f64 * 0.02, 0.0, 0.0, 0.0, 0.0, 0.0, (i % 2) as f64])
            .collect();
        let target = ActionStats::compute(&wider, &NormalizationParams::default()).unwrap();
        d.actions = vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        d.actions.truncate(7);
        let before = source.unnormalize(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        renormalize_actions(&mut d, &target);
        let a: [f64; 7] = std::array::from_fn(|k| f64::from(d.actions[k]));
        let after = target.unnormalize(&a);
        assert!((before[0] - after[0]).abs() < 1e-6, "{before:?} {after:?}");
        assert!((a[0] - -0.5).abs() < 0.02, "{a:?}");
        assert_eq!(d.info.action_stats, Some(target));
    }
}
