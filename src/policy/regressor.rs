//! An MLP regressor trained on precomputed feature vectors: the common core of the frozen-feature
//! probes and the inverse-dynamics model (both read a frozen encoder, so features are computed
//! once and only the MLP trains). Owns its parameter store; rows are `Vec<f32>`. Fitting is
//! `regressor_fit.rs` (apart, so that code that only predicts does not reach the losses).

use candle_core::DType;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::error::{PolicyError, Result};
use super::mlp::Mlp;
use super::mode::Mode;
use super::model::rows;
use super::optimizer::OptimizerConfig;
use super::params::ParamStore;

/// The loss a regressor minimises.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RegressionLoss {
    L1,
}

/// A trained MLP on features.
#[derive(Clone, Debug)]
pub struct FeatureRegressor {
    pub(super) store: ParamStore,
    pub(super) mlp: Mlp,
    pub(super) dropout: f32,
    pub(super) input_dim: usize,
}

/// How to fit a regressor.
pub struct RegressorFit<'a> {
    /// `[in, hidden…, out]`.
    pub dims: &'a [usize],
    pub dropout: f32,
    pub optimizer: OptimizerConfig,
    pub steps: usize,
    pub batch_size: usize,
    pub seed: u64,
    pub loss: RegressionLoss,
    /// Tensor name prefix (kept in checkpoints).
    pub prefix: &'a str,
}

pub(super) fn check_rows(name: &'static str, rows: &[Vec<f32>], width: usize) -> Result<()> {
    if rows.is_empty() {
        return Err(PolicyError::Dataset {
            name,
            message: "has no rows".into(),
        });
    }
    if let Some(i) = rows.iter().position(|r| r.len() != width) {
        return Err(PolicyError::Dataset {
            name,
            message: format!("row {i} has {} values, expected {width}", rows[i].len()),
        });
    }
    Ok(())
}

impl FeatureRegressor {
    /// Predictions (dropout off) for `inputs`.
    pub fn predict(&self, inputs: &[Vec<f32>]) -> Result<Vec<Vec<f32>>> {
        if inputs.is_empty() {
            return Ok(Vec::new());
        }
        check_rows("regressor inputs", inputs, self.input_dim)?;
        let x: Vec<&[f32]> = inputs.iter().map(Vec::as_slice).collect();
        let x = matrix(&x, self.input_dim, DType::F32)?;
        rows(
            &self
                .mlp
                .forward(&self.store, &x, self.dropout, &mut Mode::Eval)?,
        )
    }

    pub fn store(&self) -> &ParamStore {
        &self.store
    }

    /// Rebuilds a regressor of `dims` around a loaded store (layout checked).
    pub fn from_store(
        store: ParamStore,
        prefix: &str,
        dims: &[usize],
        dropout: f32,
    ) -> Result<Self> {
        let mut reference = ParamStore::new(DType::F32);
        let mlp = Mlp::register(&mut reference, prefix, dims, 0)?;
        store.check_layout(&reference)?;
        Ok(Self {
            store,
            mlp,
            dropout,
            input_dim: dims[0],
        })
    }
}

/// A ChaCha stream for splits and shuffles outside the training loop.
pub fn split_rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ 0x0053_504c_4954)
}

/// A `(rows, width)` tensor of `dtype` from host rows.
pub fn matrix(rows: &[&[f32]], width: usize, dtype: DType) -> Result<candle_core::Tensor> {
    let mut values = Vec::with_capacity(rows.len() * width);
    for row in rows {
        values.extend_from_slice(row);
    }
    Ok(
        candle_core::Tensor::from_vec(values, (rows.len(), width), &candle_core::Device::Cpu)?
            .to_dtype(dtype)?,
    )
}
