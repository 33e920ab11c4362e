//! Fitting a [`FeatureRegressor`]: the MLP trained on feature rows with the training loop and
//! the regression loss (the probes' and the IDM's training).

use candle_core::DType;

use super::augment::AugmentConfig;
use super::error::{PolicyError, Result};
use super::losses::l1;
use super::mlp::Mlp;
use super::mode::Mode;
use super::params::ParamStore;
use super::regressor::{FeatureRegressor, RegressionLoss, RegressorFit, check_rows, matrix};
use super::sample::BatchSampler;
use super::train_loop::{Progress, TrainConfig, TrainReport, run};

/// Fits an MLP mapping `inputs` to `targets`.
pub fn fit(
    inputs: &[Vec<f32>],
    targets: &[Vec<f32>],
    fit: &RegressorFit<'_>,
    progress: &mut dyn FnMut(&Progress<'_>),
) -> Result<(FeatureRegressor, TrainReport)> {
    let (input_dim, output_dim) = (fit.dims[0], *fit.dims.last().unwrap_or(&0));
    check_rows("regressor inputs", inputs, input_dim)?;
    check_rows("regressor targets", targets, output_dim)?;
    if inputs.len() != targets.len() {
        return Err(PolicyError::Dataset {
            name: "regressor targets",
            message: format!("{} targets for {} inputs", targets.len(), inputs.len()),
        });
    }
    let mut store = ParamStore::new(DType::F32);
    let mlp = Mlp::register(&mut store, fit.prefix, fit.dims, fit.seed)?;
    store.set_trainable(|_| true);
    let config = TrainConfig {
        steps: fit.steps,
        batch_size: fit.batch_size,
        optimizer: fit.optimizer.clone(),
        augment: AugmentConfig::none(),
        seed: fit.seed,
    };
    let mut sampler = BatchSampler::new(inputs.len(), fit.seed ^ 0x4645_4154);
    let report = run(
        &store,
        &config,
        |_, rng| {
            let indices = sampler.next_batch(fit.batch_size);
            let x: Vec<&[f32]> = indices.iter().map(|&i| inputs[i].as_slice()).collect();
            let y: Vec<&[f32]> = indices.iter().map(|&i| targets[i].as_slice()).collect();
            let x = matrix(&x, input_dim, DType::F32)?;
            let y = matrix(&y, output_dim, DType::F32)?;
            let prediction = mlp.forward(&store, &x, fit.dropout, &mut Mode::Train(rng))?;
            let loss = match fit.loss {
                RegressionLoss::L1 => l1(&prediction, &y)?,
            };
            Ok((loss, vec![]))
        },
        progress,
    )?;
    store.freeze_all();
    Ok((
        FeatureRegressor {
            store,
            mlp,
            dropout: fit.dropout,
            input_dim,
        },
        report,
    ))
}
