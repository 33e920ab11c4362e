//! Episode-level train/validation splits: episodes (not frames) are shuffled with a seeded
//! ChaCha8 RNG and the first ⌈round(n·fraction)⌉ go to validation, so frames of one episode are
//! never on both sides (a frame-level split would leak near-duplicate neighbours).

use super::training_dataset::TrainingDataset;
use crate::episode::error::EpisodeError;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

/// Episode indices on each side, ascending.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeSplit {
    pub train: Vec<usize>,
    pub validation: Vec<usize>,
}

/// Splits `episodes` episodes: round(n·fraction) to validation, at least one on each side when
/// n ≥ 2 and 0 < fraction < 1.
pub fn split_episodes(
    episodes: usize,
    validation_fraction: f64,
    seed: u64,
) -> Result<EpisodeSplit, EpisodeError> {
    if !(0.0..=1.0).contains(&validation_fraction) {
        return Err(EpisodeError::BadParameter {
            name: "validation_fraction",
            detail: format!("must be in [0, 1], got {validation_fraction}"),
        });
    }
    let mut order: Vec<usize> = (0..episodes).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let mut count = (episodes as f64 * validation_fraction).round() as usize;
    if episodes >= 2 && validation_fraction > 0.0 && validation_fraction < 1.0 {
        count = count.clamp(1, episodes - 1);
    }
    let mut validation = order[..count].to_vec();
    let mut train = order[count..].to_vec();
    validation.sort_unstable();
    train.sort_unstable();
    Ok(EpisodeSplit { train, validation })
}

impl TrainingDataset {
    /// The samples of the split's train and validation episodes.
    pub fn split(&self, split: &EpisodeSplit) -> (TrainingDataset, TrainingDataset) {
        let side = |episodes: &[usize]| {
            let rows: Vec<usize> = (0..self.len())
                .filter(|&i| {
                    episodes
                        .binary_search(&(self.episode_index[i] as usize))
                        .is_ok()
                })
                .collect();
            self.select(&rows)
        };
        (side(&split.train), side(&split.validation))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::dataset::training_dataset::tests::toy;

    #[test]
    fn splits_are_disjoint_complete_and_seeded() {
        let a = split_episodes(25, 0.2, 7).unwrap();
        assert_eq!(a, split_episodes(25, 0.2, 7).unwrap());
        assert_ne!(a, split_episodes(25, 0.2, 8).unwrap());
        assert_eq!(a.validation.len(), 5);
        let mut all: Vec<usize> = a.train.iter().chain(&a.validation).copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..25).collect::<Vec<_>>());
        assert!(a.train.iter().all(|e| !a.validation.contains(e)));
        assert_eq!(split_episodes(2, 0.1, 0).unwrap().validation.len(), 1);
        assert!(split_episodes(5, 1.5, 0).is_err());
    }

    #[test]
    fn no_episode_has_frames_on_both_sides() {
        let dataset = toy(30); // episodes 0, 1, 2 interleaved
        for seed in 0..5 {
            let split = split_episodes(3, 0.34, seed).unwrap();
            let (train, validation) = dataset.split(&split);
            assert_eq!(train.len() + validation.len(), 30);
            for e in &validation.episode_index {
                assert!(
                    !train.episode_index.contains(e),
                    "episode {e} on both sides"
                );
            }
            assert!(!train.is_empty() && !validation.is_empty());
        }
    }
}
