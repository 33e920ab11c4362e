//! The DreamGen-style inverse-dynamics model: a frozen encoder (a policy's φ_v, mean-pooled
//! tokens) and a 4-layer GELU MLP on the concatenated features of two consecutive frames → the
//! 7-dim action between them. Trained on real episodes with an 80/20 episode-level split
//! (AdamW 1e-3, batch 64, a number of epochs, L1 loss), then applied to generated frames to
//! pseudo-label them. Owns a copy of the encoder and the MLP; checkpoints as safetensors with the
//! encoder's tensors under `encoder.` and the MLP's under `idm.`. Its training is
//! `idm_training.rs` (apart, so that pseudo-labelling does not reach the training code).

use super::error::{PolicyError, Result};
use super::model::{FeatureSource, PolicyModel};
use super::regressor::FeatureRegressor;
use crate::image::RgbImage;

/// A run of consecutive frames of one real episode for the IDM: the frames and the normalized
/// action taken between frame t and t + 1 (`actions.len() == frames.len() - 1`). An episode
/// may give several runs (a dataset that skips idle rows has gaps); the 80/20 split keeps all
/// runs of one episode on one side.
#[derive(Clone, Debug, PartialEq)]
pub struct IdmEpisode {
    /// Index of the source episode.
    pub episode: u32,
    pub frames: Vec<RgbImage>,
    pub actions: Vec<[f32; 7]>,
}

/// A trained IDM.
#[derive(Clone, Debug)]
pub struct IdmModel {
    pub(super) encoder: PolicyModel,
    pub(super) mlp: FeatureRegressor,
    pub(super) hidden: usize,
    pub(super) features: FeatureSource,
}

/// Features of every consecutive pair of `frames`: [f(I_t), f(I_{t+1})].
pub(super) fn pair_features(
    encoder: &PolicyModel,
    frames: &[RgbImage],
    source: FeatureSource,
) -> Result<Vec<Vec<f32>>> {
    let refs: Vec<&RgbImage> = frames.iter().collect();
    let features = encoder.features(&refs, source)?;
    Ok(features
        .windows(2)
        .map(|pair| [pair[0].as_slice(), pair[1].as_slice()].concat())
        .collect())
}

pub(super) fn mlp_dims(encoder: &PolicyModel, hidden: usize, source: FeatureSource) -> [usize; 5] {
    let width = match source {
        FeatureSource::Backbone => encoder.config().vision_width,
        FeatureSource::Projected => encoder.config().lm_width,
    };
    [2 * width, hidden, hidden, hidden, 7]
}

impl IdmModel {
    /// The frozen encoder (its configuration names the input resolution).
    pub fn encoder(&self) -> &PolicyModel {
        &self.encoder
    }

    /// Pseudo-actions for a video: one 7-dim action per consecutive frame pair.
    pub fn pseudo_label(&self, frames: &[RgbImage]) -> Result<Vec<[f32; 7]>> {
        if frames.len() < 2 {
            return Ok(Vec::new());
        }
        let predictions =
            self.mlp
                .predict(&pair_features(&self.encoder, frames, self.features)?)?;
        Ok(predictions
            .iter()
            .map(|a| [a[0], a[1], a[2], a[3], a[4], a[5], a[6]])
            .collect())
    }

    /// Checkpoint bytes: the encoder's checkpoint and the MLP in one safetensors file.
    pub fn to_safetensors(&self) -> Result<Vec<u8>> {
        let encoder = self.encoder.to_safetensors()?;
        let mut store = super::params::ParamStore::new(candle_core::DType::F32);
        store.copy_prefix_from(self.mlp.store(), "")?;
        let header = serde_json::json!({
            "hidden": self.hidden,
            "features": self.features,
            "encoder_safetensors_len": encoder.len(),
        })
        .to_string();
        let mlp = store.to_safetensors("gra_repro.idm", header)?;
        // Two safetensors files back to back, the first prefixed by its 8-byte length.
        let mut out = (encoder.len() as u64).to_le_bytes().to_vec();
        out.extend_from_slice(&encoder);
        out.extend_from_slice(&mlp);
        Ok(out)
    }

    /// Reads bytes written by [`Self::to_safetensors`].
    pub fn from_safetensors(bytes: &[u8]) -> Result<Self> {
        let bad = || PolicyError::Checkpoint("truncated IDM checkpoint".into());
        let length_bytes: [u8; 8] = bytes
            .get(..8)
            .ok_or_else(bad)?
            .try_into()
            .map_err(|_| bad())?;
        let length = u64::from_le_bytes(length_bytes) as usize;
        let encoder_bytes = bytes.get(8..8 + length).ok_or_else(bad)?;
        let encoder = PolicyModel::from_safetensors(encoder_bytes)?;
        let (store, header) = super::params::ParamStore::from_safetensors(
            &bytes[8 + length..],
            "gra_repro.idm",
            candle_core::DType::F32,
        )?;
        let header: serde_json::Value = serde_json::from_str(&header)
            .map_err(|e| PolicyError::Checkpoint(format!("invalid IDM metadata: {e}")))?;
        let hidden = header["hidden"]
            .as_u64()
            .ok_or_else(|| PolicyError::Checkpoint("IDM metadata lacks `hidden`".into()))?
            as usize;
        let features: FeatureSource = serde_json::from_value(header["features"].clone())
            .map_err(|e| PolicyError::Checkpoint(format!("IDM metadata `features`: {e}")))?;
        let dims = mlp_dims(&encoder, hidden, features);
        let mlp = FeatureRegressor::from_store(store, "idm", &dims, 0.0)?;
        Ok(Self {
            encoder,
            mlp,
            hidden,
            features,
        })
    }
}
