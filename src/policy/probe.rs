//! Frozen-feature probes (the paper's diagnostics): a 2-layer MLP (256 hidden, GELU, dropout 0.1,
//! Adam 1e-3) fitted on frozen features (e.g. mean-pooled visual tokens, or two frames' features
//! concatenated) to targets, evaluated on a validation split: mean L1, σ-normalized L1 (each
//! output dimension's mean absolute error divided by that dimension's standard deviation over the
//! validation targets, then averaged), and for pixel targets the fraction within a threshold.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::error::{PolicyError, Result};
use super::optimizer::OptimizerConfig;
use super::regressor::{RegressionLoss, RegressorFit};
use super::regressor_fit::fit;

/// Probe parameters. Defaults: the paper's architecture and optimiser; 500 steps (paper: 5 K).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ProbeConfig {
    /// Hidden width. Default 256.
    pub hidden: usize,
    /// Dropout after the hidden layer. Default 0.1.
    pub dropout: f32,
    /// Adam learning rate (constant, no weight decay). Default 1e-3.
    pub lr: f64,
    /// Default 500.
    pub steps: usize,
    /// Default 64.
    pub batch_size: usize,
    /// Default 0.
    pub seed: u64,
}

impl Default for ProbeConfig {
    fn default() -> Self {
        Self {
            hidden: 256,
            dropout: 0.1,
            lr: 1e-3,
            steps: 500,
            batch_size: 64,
            seed: 0,
        }
    }
}

/// A probe's validation errors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ProbeResult {
    /// Mean |ŷ − y| over validation rows and dimensions, target units.
    pub l1: f64,
    /// Mean over dimensions of MAE_d / σ_d (σ of the validation targets).
    pub sigma_normalized_l1: f64,
    /// σ_d of the validation targets.
    pub sigma: Vec<f64>,
    /// The validation predictions, row by row.
    pub predictions: Vec<Vec<f32>>,
}

/// Fits a probe on (`train_x`, `train_y`) and evaluates it on (`val_x`, `val_y`).
pub fn train_probe(
    train_x: &[Vec<f32>],
    train_y: &[Vec<f32>],
    val_x: &[Vec<f32>],
    val_y: &[Vec<f32>],
    config: &ProbeConfig,
) -> Result<ProbeResult> {
    let (Some(x0), Some(y0)) = (train_x.first(), train_y.first()) else {
        return Err(PolicyError::Dataset {
            name: "probe training split",
            message: "is empty".into(),
        });
    };
    if val_y.is_empty() || val_x.len() != val_y.len() {
        return Err(PolicyError::Dataset {
            name: "probe validation split",
            message: format!("{} inputs for {} targets", val_x.len(), val_y.len()),
        });
    }
    let optimizer = OptimizerConfig {
        lr: config.lr,
        weight_decay: 0.0,
        warmup_fraction: 0.0,
        min_lr_ratio: 1.0,
        ..OptimizerConfig::default()
    };
    let dims = [x0.len(), config.hidden, y0.len()];
    let regressor = RegressorFit {
        dims: &dims,
        dropout: config.dropout,
        optimizer,
        steps: config.steps,
        batch_size: config.batch_size,
        seed: config.seed,
        loss: RegressionLoss::L1,
        prefix: "probe",
    };
    let (probe, _) = fit(train_x, train_y, &regressor, &mut |_| {})?;
    let predictions = probe.predict(val_x)?;
    Ok(evaluate(predictions, val_y))
}

/// L1 and σ-normalized L1 of `predictions` against `targets` (σ from `targets`).
pub fn evaluate(predictions: Vec<Vec<f32>>, targets: &[Vec<f32>]) -> ProbeResult {
    let width = targets.first().map_or(0, Vec::len);
    let n = targets.len() as f64;
    let mut mae = vec![0.0f64; width];
    let mut mean = vec![0.0f64; width];
    for (p, t) in predictions.iter().zip(targets) {
        for d in 0..width {
            mae[d] += (f64::from(p[d]) - f64::from(t[d])).abs() / n;
            mean[d] += f64::from(t[d]) / n;
        }
    }
    let mut sigma = vec![0.0f64; width];
    for t in targets {
        for d in 0..width {
            sigma[d] += (f64::from(t[d]) - mean[d]).powi(2) / n;
        }
    }
    for s in sigma.iter_mut() {
        *s = s.sqrt();
    }
    let l1 = mae.iter().sum::<f64>() / width.max(1) as f64;
    // A constant validation dimension has no spread to normalize by; it is left out.
    let normalized: Vec<f64> = mae
        .iter()
        .zip(&sigma)
        .filter(|(_, s)| **s > 1e-12)
        .map(|(m, s)| m / s)
        .collect();
    let sigma_normalized_l1 = normalized.iter().sum::<f64>() / normalized.len().max(1) as f64;
    ProbeResult {
        l1,
        sigma_normalized_l1,
        sigma,
        predictions,
    }
}

/// Fraction of rows whose first two values (normalized u, v) lie within `threshold_px` pixels of
/// the target in an image of `width_px`×`height_px`.
pub fn fraction_within_px(
    predictions: &[Vec<f32>],
    targets: &[Vec<f32>],
    width_px: f64,
    height_px: f64,
    threshold_px: f64,
) -> f64 {
    let hits = predictions
        .iter()
        .zip(targets)
        .filter(|(p, t)| {
            let du = (f64::from(p[0]) - f64::from(t[0])) * width_px;
            let dv = (f64::from(p[1]) - f64::from(t[1])) * height_px;
            (du * du + dv * dv).sqrt() <= threshold_px
        })
        .count();
    hits as f64 / targets.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalized_l1_and_pixel_fraction_by_hand() {
        let targets = vec![vec![0.0, 0.5], vec![1.0, 0.5]];
        let predictions = vec![vec![0.5, 0.5], vec![1.0, 0.6]];
        let r = evaluate(predictions.clone(), &targets);
        // MAE = (0.25, 0.05); σ = (0.5, 0) → only dimension 0 is normalized: 0.5.
        assert!((r.l1 - 0.15).abs() < 1e-6);
        assert!((r.sigma_normalized_l1 - 0.5).abs() < 1e-6);
        // 100×100 px: errors 50 px and 10 px.
        assert_eq!(
            fraction_within_px(&predictions, &targets, 100.0, 100.0, 10.0001),
            0.5
        );
    }

    #[test]
    fn probe_learns_a_nonlinear_map() {
        // y = (x0², |x1|) on a grid; a probe must beat the validation σ by far.
        let mut xs = Vec::new();
        let mut ys = Vec::new();
        for i in 0..400 {
            let a = (i % 20) as f32 / 10.0 - 1.0;
            let b = (i / 20) as f32 / 10.0 - 1.0;
            xs.push(vec![a, b, a * b]);
            ys.push(vec![a * a, b.abs()]);
        }
        // Every fourth grid point is held out (interpolation, not extrapolation).
        let split = |v: &[Vec<f32>], held: bool| -> Vec<Vec<f32>> {
            v.iter()
                .enumerate()
                .filter(|(i, _)| (i % 4 == 0) == held)
                .map(|(_, r)| r.clone())
                .collect()
        };
        let (train_x, val_x) = (split(&xs, false), split(&xs, true));
        let (train_y, val_y) = (split(&ys, false), split(&ys, true));
        let config = ProbeConfig {
            steps: 400,
            ..ProbeConfig::default()
        };
        let r = train_probe(&train_x, &train_y, &val_x, &val_y, &config).unwrap();
        assert!(r.sigma_normalized_l1 < 0.35, "{}", r.sigma_normalized_l1);
    }
}
