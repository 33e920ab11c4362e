//! Generic self-supervised pre-training of φ_v, the stand-in for the off-the-shelf SigLIP:
//! masked-patch reconstruction in the manner of SimMIM (Xie et al. 2022). A seeded fraction of
//! each image's patch embeddings is replaced by a learned mask token, φ_v encodes the sequence,
//! a linear decoder maps each visual token back to its P·P·3 pixels, and the loss is the mean
//! absolute error over the masked patches' pixels (in [-1, 1] units). No labels of any task.
//! Trains φ_v's base weights; the mask token and decoder are dropped afterwards.

use candle_core::{Device, Tensor};
use rand::seq::SliceRandom;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::config::ModelConfig;
use super::error::{PolicyError, Result};
use super::linear::Linear;
use super::losses::masked_l1;
use super::model::{PolicyModel, groups};
use super::params::Init;
use super::sample::{BatchSampler, check_image};
use super::tokenizer::Tokenizer;
use super::train_loop::{Progress, TrainConfig, TrainReport, run};
use crate::image::RgbImage;

/// Pre-training parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PretrainConfig {
    pub train: TrainConfig,
    /// Fraction of patches masked per image. Default [`DEFAULT_MASK_RATIO`].
    pub mask_ratio: f64,
    /// Seed of the model's initial weights (every part, not only φ_v). Default 0.
    pub init_seed: u64,
}

impl Default for PretrainConfig {
    fn default() -> Self {
        Self {
            train: TrainConfig::default(),
            mask_ratio: DEFAULT_MASK_RATIO,
            init_seed: 0,
        }
    }
}

/// The default fraction of patches masked per image.
pub const DEFAULT_MASK_RATIO: f64 = 0.5;

impl PretrainConfig {
    /// Patches masked per image for a model of `model_config`, or an error naming `mask_ratio`
    /// when that masks none or all of them; then the schedule's checks.
    pub fn validate(&self, model_config: &ModelConfig) -> Result<usize> {
        let n = model_config.num_patches();
        let masked = (self.mask_ratio * n as f64).round() as usize;
        if !self.mask_ratio.is_finite() || masked == 0 || masked >= n {
            return Err(PolicyError::InvalidConfig {
                field: "mask_ratio",
                message: format!(
                    "{} masks {masked} of {n} patches; choose a ratio that masks some but not all",
                    self.mask_ratio
                ),
            });
        }
        self.train.validate()?;
        Ok(masked)
    }
}

/// Creates a policy of `model_config` with `tokenizer` and pre-trains its backbone on `images`.
pub fn pretrain(
    model_config: ModelConfig,
    tokenizer: Tokenizer,
    images: &[RgbImage],
    config: &PretrainConfig,
    progress: &mut dyn FnMut(&Progress<'_>),
) -> Result<(PolicyModel, TrainReport)> {
    if images.is_empty() {
        return Err(PolicyError::Dataset {
            name: "pretrain images",
            message: "has no images".into(),
        });
    }
    for (i, image) in images.iter().enumerate() {
        check_image(i, image, &model_config)?;
    }
    let n = model_config.num_patches();
    let masked = config.validate(&model_config)?;
    let mut model = PolicyModel::new(model_config, tokenizer, config.init_seed)?;
    let (width, values) = (model.config().vision_width, model.config().patch_values());
    let decoder = Linear::register(
        model.store_mut(),
        "pretrain.decoder",
        width,
        values,
        None,
        config.init_seed,
    )?;
    model.store_mut().add(
        "pretrain.mask_token",
        &[width],
        Init::Normal(0.02),
        config.init_seed,
    )?;
    model
        .store_mut()
        .set_trainable(|name| groups::is_vision_base(name) || name.starts_with("pretrain."));
    let train = &config.train;
    let mut sampler = BatchSampler::new(images.len(), train.seed ^ 0x5052_4554);
    let dtype = model.store().dtype();
    let report = run(
        model.store(),
        train,
        |_, rng| {
            let indices = sampler.next_batch(train.batch_size);
            let batch: Vec<&RgbImage> = indices.iter().map(|&i| &images[i]).collect();
            let instructions = vec![""; batch.len()];
            let inputs =
                model.input_batch(&batch, &instructions, &[], Some((&train.augment, rng)))?;
            let mut mask = vec![0f32; batch.len() * n];
            let mut order: Vec<usize> = (0..n).collect();
            for row in mask.chunks_exact_mut(n) {
                order.shuffle(rng);
                for &p in &order[..masked] {
                    row[p] = 1.0;
                }
            }
            let mask =
                Tensor::from_vec(mask, (batch.len(), n, 1), &Device::Cpu)?.to_dtype(dtype)?;
            let embedded = model.embed_patches(&inputs.patches)?;
            let token = model.store().get("pretrain.mask_token")?;
            // e' = e (1 − m) + token · m
            let embedded =
                (embedded.broadcast_mul(&(1.0 - &mask)?)? + mask.broadcast_mul(&token)?)?;
            let visual = model.backbone_from_embedded(&embedded)?;
            let reconstruction = decoder.forward(model.store(), &visual, 0.0)?;
            let loss = masked_l1(
                &reconstruction,
                &inputs.patches,
                &mask,
                batch.len() * masked * values,
            )?;
            Ok((loss.clone(), vec![("reconstruction_l1", loss)]))
        },
        progress,
    )?;
    model.store_mut().remove_prefix("pretrain.");
    model.store_mut().freeze_all();
    Ok((model, report))
}
