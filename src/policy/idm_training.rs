//! Training the inverse-dynamics model (`idm.rs`): features of consecutive real frames from
//! the frozen encoder, an 80/20 episode-level split, the MLP fitted with an L1 loss (AdamW 1e-3,
//! batch 64, a number of epochs; the paper's appendix), and the held-out error against the
//! training mean's.

use rand::seq::SliceRandom;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::error::{PolicyError, Result};
use super::idm::{IdmEpisode, IdmModel, mlp_dims, pair_features};
use super::model::{FeatureSource, PolicyModel};
use super::optimizer::OptimizerConfig;
use super::probe::evaluate;
use super::regressor::{RegressionLoss, RegressorFit, split_rng};
use super::regressor_fit::fit;
use super::train_loop::{Progress, TrainReport};

/// IDM parameters. Defaults: the paper's appendix (AdamW 1e-3 constant, batch 64, 80/20 split)
/// with 30 epochs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct IdmConfig {
    /// Hidden width of the 4-layer MLP. Default 256.
    pub hidden: usize,
    /// Default 30 (paper: 30).
    pub epochs: usize,
    /// Default 64 (paper: 64).
    pub batch_size: usize,
    pub optimizer: OptimizerConfig,
    /// Fraction of episodes held out for validation. Default 0.2.
    pub validation_fraction: f64,
    /// Seed of the split, the initial weights and the batch order. Default 0.
    pub seed: u64,
    /// Which frozen features of a frame the MLP reads. Default `backbone` (the mean-pooled
    /// tokens of φ_v, as the paper's frozen SigLIP encoder).
    pub features: FeatureSource,
}

impl Default for IdmConfig {
    fn default() -> Self {
        Self {
            hidden: 256,
            epochs: 30,
            batch_size: 64,
            optimizer: OptimizerConfig {
                lr: 1e-3,
                warmup_fraction: 0.0,
                min_lr_ratio: 1.0,
                ..OptimizerConfig::default()
            },
            validation_fraction: 0.2,
            seed: 0,
            features: FeatureSource::Backbone,
        }
    }
}

impl IdmConfig {
    /// Checks the sizes, the split and the optimiser; an error names the field.
    pub fn validate(&self) -> Result<()> {
        let at_least_one = [
            ("hidden", self.hidden),
            ("epochs", self.epochs),
            ("batch_size", self.batch_size),
        ];
        for (field, value) in at_least_one {
            if value == 0 {
                return Err(PolicyError::InvalidConfig {
                    field,
                    message: "must be at least 1".into(),
                });
            }
        }
        if !(self.validation_fraction > 0.0 && self.validation_fraction < 1.0) {
            return Err(PolicyError::InvalidConfig {
                field: "validation_fraction",
                message: format!("{} is not in (0, 1)", self.validation_fraction),
            });
        }
        self.optimizer.validate_as_field()
    }
}

/// What training measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct IdmReport {
    pub train: TrainReport,
    /// Indices of the source episodes held out (`IdmEpisode::episode`).
    pub validation_episodes: Vec<u32>,
    /// Mean L1 on the held-out transitions, normalized units.
    pub validation_l1: f64,
    /// Mean L1 of predicting the training mean on the held-out transitions (the floor to beat).
    pub validation_l1_of_mean: f64,
}

/// Trains an IDM on `episodes` with the frozen `encoder`.
pub fn train_idm(
    encoder: &PolicyModel,
    episodes: &[IdmEpisode],
    config: &IdmConfig,
    progress: &mut dyn FnMut(&Progress<'_>),
) -> Result<(IdmModel, IdmReport)> {
    config.validate()?;
    for (i, episode) in episodes.iter().enumerate() {
        if episode.frames.len() < 2 || episode.actions.len() + 1 != episode.frames.len() {
            return Err(PolicyError::Target {
                sample: i,
                field: "actions",
                message: format!(
                    "episode has {} frames and {} actions; it needs at least 2 frames and one \
                     action between each consecutive pair",
                    episode.frames.len(),
                    episode.actions.len()
                ),
            });
        }
    }
    let mut sources: Vec<u32> = episodes.iter().map(|e| e.episode).collect();
    sources.sort_unstable();
    sources.dedup();
    let validation_count = (config.validation_fraction * sources.len() as f64).round() as usize;
    if sources.len() < 2 || validation_count == 0 || validation_count >= sources.len() {
        return Err(PolicyError::Dataset {
            name: "idm episodes",
            message: format!(
                "{} episodes cannot be split {}/{} by episode; give at least 2 and a fraction \
                 that leaves both sides non-empty",
                sources.len(),
                1.0 - config.validation_fraction,
                config.validation_fraction
            ),
        });
    }
    let mut order = sources;
    order.shuffle(&mut split_rng(config.seed));
    let mut validation_episodes = order[..validation_count].to_vec();
    validation_episodes.sort_unstable();
    let (mut train_x, mut train_y, mut val_x, mut val_y) = (vec![], vec![], vec![], vec![]);
    for episode in episodes {
        let features = pair_features(encoder, &episode.frames, config.features)?;
        let held_out = validation_episodes.binary_search(&episode.episode).is_ok();
        for (x, y) in features.into_iter().zip(&episode.actions) {
            if held_out {
                val_x.push(x);
                val_y.push(y.to_vec());
            } else {
                train_x.push(x);
                train_y.push(y.to_vec());
            }
        }
    }
    let steps_per_epoch = train_x.len().div_ceil(config.batch_size.max(1));
    let dims = mlp_dims(encoder, config.hidden, config.features);
    let regressor = RegressorFit {
        dims: &dims,
        dropout: 0.0,
        optimizer: config.optimizer.clone(),
        steps: config.epochs * steps_per_epoch,
        batch_size: config.batch_size,
        seed: config.seed,
        loss: RegressionLoss::L1,
        prefix: "idm",
    };
    let (mlp, train) = fit(&train_x, &train_y, &regressor, progress)?;
    let validation_l1 = evaluate(mlp.predict(&val_x)?, &val_y).l1;
    let mut mean = vec![0.0f32; 7];
    for y in &train_y {
        for d in 0..7 {
            mean[d] += y[d] / train_y.len() as f32;
        }
    }
    let validation_l1_of_mean = evaluate(vec![mean; val_y.len()], &val_y).l1;
    let mut encoder = encoder.deep_clone()?;
    encoder.store_mut().freeze_all();
    Ok((
        IdmModel {
            encoder,
            mlp,
            hidden: config.hidden,
            features: config.features,
        },
        IdmReport {
            train,
            validation_episodes,
            validation_l1,
            validation_l1_of_mean,
        },
    ))
}
