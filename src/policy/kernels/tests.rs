//! Gradient checks of the kernels: central finite differences in f64 against each backward
//! pass, and the fused kernels against the test-only references.

use super::layer_norm::layer_norm_last_dim;
use super::reference::{masked_softmax, softmax_last_dim};
use super::*;
use candle_core::{Device, Var};

/// The `(rows, columns)` f64 matrix of sin(i·k), i the row-major index.
fn sines((rows, columns): (usize, usize), k: f64) -> Tensor {
    sine_vector(rows * columns, k)
        .reshape((rows, columns))
        .unwrap()
}

/// The f64 vector of sin(i·k), i = 0..n.
fn sine_vector(n: usize, k: f64) -> Tensor {
    Tensor::from_iter((0..n).map(|i| (i as f64 * k).sin()), &Device::Cpu).unwrap()
}

/// The values of an f64 tensor of any shape, row-major.
fn values_of(t: &Tensor) -> Vec<f64> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

/// The gradient of the scalar `loss` with respect to `x`, row-major.
fn gradient_of(loss: &Tensor, x: &Tensor) -> Vec<f64> {
    values_of(loss.backward().unwrap().get(x).unwrap())
}

/// Asserts that `ours` and `reference` agree element by element within `tolerance`.
fn assert_close(ours: &[f64], reference: &[f64], tolerance: f64) {
    assert_eq!(ours.len(), reference.len());
    for (a, r) in ours.iter().zip(reference) {
        assert!(
            (a - r).abs() < tolerance,
            "{ours:?} vs {reference:?} (tolerance {tolerance})"
        );
    }
}

/// Central finite differences of `sum(f(x) * w)` against the backward pass, in f64.
fn check(f: impl Fn(&Tensor) -> Result<Tensor>) {
    let device = Device::Cpu;
    let values: Vec<f64> = (0..24)
        .map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.3)
        .collect();
    let weights: Vec<f64> = (0..24).map(|i| ((i * 13 % 7) as f64 - 3.0) * 0.5).collect();
    let w = Tensor::from_vec(weights, (4, 6), &device).unwrap();
    let x = Var::from_vec(values.clone(), (4, 6), &device).unwrap();
    let loss = (f(x.as_tensor()).unwrap() * &w).unwrap().sum_all().unwrap();
    let analytic = gradient_of(&loss, x.as_tensor());
    assert_finite_differences(&values, (4, 6), &analytic, |t| {
        (f(t).unwrap() * &w).unwrap().sum_all().unwrap()
    });
}

/// Asserts that `analytic` is the gradient of the scalar `loss` at `values` (shape
/// `shape`), element by element, by central differences.
fn assert_finite_differences(
    values: &[f64],
    shape: impl candle_core::shape::ShapeWithOneHole + Copy,
    analytic: &[f64],
    loss: impl Fn(&Tensor) -> Tensor,
) {
    let h = 1e-6;
    for i in 0..values.len() {
        let eval = |delta: f64| {
            let mut v = values.to_vec();
            v[i] += delta;
            let t = Tensor::from_vec(v, shape, &Device::Cpu).unwrap();
            loss(&t).to_scalar::<f64>().unwrap()
        };
        let numeric = (eval(h) - eval(-h)) / (2.0 * h);
        assert!(
            (numeric - analytic[i]).abs() < 1e-6 * (1.0 + numeric.abs()),
            "element {i}: numeric {numeric} vs analytic {}",
            analytic[i]
        );
    }
}

#[test]
fn softmax_gradient_matches_finite_differences() {
    check(softmax_last_dim);
}

#[test]
fn layer_norm_gradient_matches_finite_differences() {
    check(|x| layer_norm_last_dim(x, 1e-5));
}

#[test]
fn gelu_gradient_matches_finite_differences() {
    check(gelu);
}

#[test]
fn linear_gradients_match_finite_differences() {
    let w = sines((6, 6), 0.7);
    let b = sine_vector(6, 1.3);
    // Gradient with respect to x.
    check(|x| linear(x, &w, &b));
    // Gradient with respect to W (the checked variable is the (4, 6) weight).
    let x = sines((4, 4), 0.37);
    check(|weight| linear(&x, weight, &b));
    // Gradient with respect to b, broadcast over rows by a 4×6 weight of the bias.
    let w4 = sines((4, 6), 0.9);
    check(|bias| {
        let row = bias.sum(0)?;
        linear(&x, &w4, &row)
    });
}

#[test]
fn masked_softmax_matches_softmax_and_its_gradient() {
    let device = Device::Cpu;
    // Scores (1, 4, 6, 6) seen by `check` as (4, 6) rows: reshape inside the closure.
    let mask = Tensor::new(&[[[[0.0f64, 0.0, -1e9, 0.0, 0.0, -1e9]]]], &device).unwrap();
    let f = |x: &Tensor| -> Result<Tensor> {
        let scores = x.reshape((1, 1, 4, 6))?;
        let padded = Tensor::cat(&[&scores, &scores.zeros_like()?.narrow(2, 0, 2)?], 2)?;
        masked_softmax(&padded, &mask, 0.7)?
            .narrow(2, 0, 4)?
            .reshape((4, 6))
    };
    check(f);
    let x = Tensor::from_iter((0..36).map(|i| (i as f64 * 0.3).cos()), &device)
        .unwrap()
        .reshape((1, 1, 6, 6))
        .unwrap();
    let ours = values_of(&masked_softmax(&x, &mask, 0.7).unwrap());
    let scaled = (x * 0.7).unwrap().broadcast_add(&mask).unwrap();
    let reference = values_of(&softmax_last_dim(&scaled).unwrap());
    assert_close(&ours, &reference, 1e-12);
    assert!(ours[2].abs() < 1e-300 && ours[5].abs() < 1e-300);
}

#[test]
fn lora_linear_matches_unfused_ops_and_finite_differences() {
    let w = sines((6, 6), 0.7);
    let b = sine_vector(6, 1.3);
    let a = sines((6, 2), 0.5);
    let bm = sines((2, 6), 0.9);
    let x = sines((4, 6), 0.37);
    let ours = values_of(&lora_linear(&x, &w, &b, &a, &bm, 1.5).unwrap());
    let reference = (x.matmul(&w).unwrap().broadcast_add(&b).unwrap()
        + (x.matmul(&a).unwrap().matmul(&bm).unwrap() * 1.5).unwrap())
    .unwrap();
    assert_close(&ours, &values_of(&reference), 1e-12);
    check(|x| lora_linear(x, &w, &b, &a, &bm, 1.5));
    // A as the checked variable: (4, 6) rows are A's transpose for a 4-wide input.
    let x4 = sines((4, 4), 0.21);
    let w4 = sines((4, 6), 0.3);
    let b6 = sine_vector(6, 0.8);
    let bm66 = sines((6, 6), 0.6);
    check(|at| lora_linear(&x4, &w4, &b6, &at.t()?.contiguous()?.t()?, &bm66, 0.5));
    check(|wt| lora_linear(&x4, wt, &b6, &w4, &bm66, 0.5));
    let a46 = w4.clone();
    check(|bt| {
        let bt6 = Tensor::cat(&[bt, &bt.narrow(0, 0, 2)?], 0)?;
        lora_linear(&x4, &w4, &b6, &a46, &bt6, 0.5)
    });
}

#[test]
fn affine_layer_norm_gradients_match_finite_differences() {
    let device = Device::Cpu;
    let gamma = Tensor::new(&[1.5f64, -0.5, 0.7, 1.0, 2.0, 0.3], &device).unwrap();
    let beta = Tensor::new(&[0.1f64, 0.0, -0.3, 0.2, 0.0, 0.5], &device).unwrap();
    check(|x| affine_layer_norm(x, &gamma, &beta, 1e-5));
}

#[test]
fn linear_and_affine_norm_match_unfused_candle_ops() {
    let device = Device::Cpu;
    let x = sines((5, 8), 0.61);
    let w = Tensor::from_iter((0..24).map(|i| (i as f64 * 0.23).cos()), &device)
        .unwrap()
        .reshape((8, 3))
        .unwrap();
    let b = Tensor::new(&[0.5f64, -1.0, 2.0], &device).unwrap();
    let ours = values_of(&linear(&x, &w, &b).unwrap());
    let reference = values_of(&x.matmul(&w).unwrap().broadcast_add(&b).unwrap());
    assert_close(&ours, &reference, 1e-12);
    let gamma = Tensor::from_iter((0..8).map(|i| 0.5 + i as f64 * 0.1), &device).unwrap();
    let beta = Tensor::from_iter((0..8).map(|i| i as f64 * -0.2), &device).unwrap();
    let ours = values_of(&affine_layer_norm(&x, &gamma, &beta, 1e-5).unwrap());
    let reference = candle_nn::ops::layer_norm_slow(&x, &gamma, &beta, 1e-5).unwrap();
    assert_close(&ours, &values_of(&reference), 1e-9);
}

/// The unfused attention the fused op replaced: reshape, permute, q kᵀ, masked softmax, · v.
fn reference_attention(qkv: &Tensor, mask: &Tensor, heads: usize) -> Result<Tensor> {
    let (batch, sequence, three_width) = qkv.dims3()?;
    let width = three_width / 3;
    let head_dim = width / heads;
    let qkv = qkv
        .reshape((batch, sequence, 3, heads, head_dim))?
        .permute((2, 0, 3, 1, 4))?
        .contiguous()?;
    let (q, k, v) = (qkv.get(0)?, qkv.get(1)?, qkv.get(2)?);
    let scores = q.matmul(&k.t()?)?;
    let weights = masked_softmax(&scores, mask, 1.0 / (head_dim as f64).sqrt())?;
    weights
        .matmul(&v)?
        .transpose(1, 2)?
        .reshape((batch, sequence, width))
}

#[test]
fn attention_matches_unfused_ops_and_finite_differences() {
    let device = Device::Cpu;
    let (batch, sequence, heads, width) = (2, 3, 2, 4);
    let values: Vec<f64> = (0..batch * sequence * 3 * width)
        .map(|i| (i as f64 * 0.37).sin())
        .collect();
    let shape = (batch, sequence, 3 * width);
    let mask = Tensor::new(&[[[[0.0f64, -1e9, 0.0]]], [[[0.0, 0.0, 0.0]]]], &device).unwrap();
    let weights = Tensor::from_iter(
        (0..batch * sequence * width).map(|i| ((i * 7 % 5) as f64 - 2.0) * 0.5),
        &device,
    )
    .unwrap()
    .reshape((batch, sequence, width))
    .unwrap();
    let qkv = Var::from_vec(values.clone(), shape, &device).unwrap();
    let fused = attention(qkv.as_tensor(), &mask, heads, 1.0 / 2f64.sqrt()).unwrap();
    let reference = reference_attention(qkv.as_tensor(), &mask, heads).unwrap();
    assert_close(&values_of(&fused), &values_of(&reference), 1e-12);
    let loss = |t: &Tensor| {
        (attention(t, &mask, heads, 1.0 / 2f64.sqrt()).unwrap() * &weights)
            .unwrap()
            .sum_all()
            .unwrap()
    };
    let analytic = gradient_of(&loss(qkv.as_tensor()), qkv.as_tensor());
    let reference_loss = (reference * &weights).unwrap().sum_all().unwrap();
    let reference_grad = gradient_of(&reference_loss, qkv.as_tensor());
    assert_finite_differences(&values, shape, &analytic, loss);
    assert_close(&analytic, &reference_grad, 1e-10);
}

#[test]
fn fast_f32_exp_is_within_two_ulp() {
    for i in -8700..=8800 {
        let x = i as f32 / 100.0;
        let ours = Real::exp(x);
        let reference = f64::from(x).exp();
        let relative = (f64::from(ours) - reference).abs() / reference;
        assert!(relative < 2.5e-7, "exp({x}): {ours} vs {reference}");
    }
    assert!(Real::exp(-1e9f32) < 1e-37);
}

#[test]
fn fast_f32_erf_is_within_its_bound() {
    for i in -4000..=4000 {
        let x = i as f64 / 1000.0;
        let ours = f64::from(Real::erf(x as f32));
        let reference = candle_core::cpu::erf::erf_f64(f64::from(x as f32));
        assert!(
            (ours - reference).abs() < 5e-7,
            "erf({x}): {ours} vs {reference}"
        );
    }
}

#[test]
fn forward_values_match_reference_formulas() {
    let device = Device::Cpu;
    let x = Tensor::new(&[[1.0f64, 2.0, 3.0]], &device).unwrap();
    let s = values_of(&softmax_last_dim(&x).unwrap());
    let z: f64 = [1.0f64, 2.0, 3.0].iter().map(|v| v.exp()).sum();
    for (i, v) in [1.0f64, 2.0, 3.0].iter().enumerate() {
        assert!((s[i] - v.exp() / z).abs() < 1e-12);
    }
    let n = values_of(&layer_norm_last_dim(&x, 0.0).unwrap());
    let sd = (2.0f64 / 3.0).sqrt();
    assert!((n[0] + 1.0 / sd).abs() < 1e-9 && n[1].abs() < 1e-12);
    // GELU(1) = Φ(1) = 0.841344746…
    let g = values_of(&gelu(&x).unwrap());
    assert!((g[0] - 0.841_344_746_068_542_9).abs() < 1e-7);
}
