//! The training losses, each averaged over the batch. L_act: mean absolute error over every
//! element of the chunk (OFT's L1). L_2D: the paper's ‖ŷ − y‖²₂, summed over the 2K outputs and
//! averaged over the batch (Eq. for L_syn and L_real). The native step's per-row terms with
//! their gradients ([`l1_terms`], [`squared_l2_terms`]); the masked-patch reconstruction loss of
//! pretraining ([`masked_l1`]); and the candle L1 the regressors (probes, IDM) train with
//! ([`l1`]; prediction and target `(B, width)`).

use candle_core::Tensor;

use super::error::Result;

/// One row's part of L_act: |ŷ − y| of each value added to `sum` (in f64, in order), and its
/// gradient pushed onto `gradient`: `scale`·sign(ŷ − y), +1 at 0 as candle's (`scale` is 1 /
/// the number of values the batch's mean is over).
pub fn l1_terms(
    prediction: &[f32],
    target: &[f32],
    scale: f32,
    sum: &mut f64,
    gradient: &mut Vec<f32>,
) {
    for (&y, &t) in prediction.iter().zip(target) {
        let difference = y - t;
        *sum += f64::from(difference.abs());
        gradient.push(if difference >= 0.0 { scale } else { -scale });
    }
}

/// One row's part of L_2D: (ŷ − y)² of each value added to `sum` (in f64, in order), and
/// `scale`·(ŷ − y) pushed onto `gradient` (`scale` = 2λ / batch size).
pub fn squared_l2_terms(
    prediction: &[f32],
    target: &[f32],
    scale: f32,
    sum: &mut f64,
    gradient: &mut Vec<f32>,
) {
    for (&y, &t) in prediction.iter().zip(target) {
        let difference = y - t;
        *sum += f64::from(difference) * f64::from(difference);
        gradient.push(scale * difference);
    }
}

/// The masked-patch pretraining loss: Σ |ŷ − y|·m over every element, divided by `count` (the
/// number of masked values); `mask` broadcasts over the last axis.
pub fn masked_l1(
    prediction: &Tensor,
    target: &Tensor,
    mask: &Tensor,
    count: usize,
) -> Result<Tensor> {
    let error = (prediction - target)?
        .abs()?
        .broadcast_mul(mask)?
        .sum_all()?;
    Ok((error / count as f64)?)
}

/// mean |ŷ − y| over all elements.
pub fn l1(prediction: &Tensor, target: &Tensor) -> Result<Tensor> {
    Ok((prediction - target)?.abs()?.mean_all()?)
}

/// mean over the batch of Σ_j (ŷ_j − y_j)² (the native step computes L_2D itself; this is its
/// reference in the tests).
#[cfg(test)]
pub fn squared_l2(prediction: &Tensor, target: &Tensor) -> Result<Tensor> {
    Ok((prediction - target)?.sqr()?.sum(1)?.mean_all()?)
}
