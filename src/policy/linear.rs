//! A linear layer with an optional LoRA adapter (Hu et al. 2021):
//! y = x W + b + (alpha / r) · (x A) B, with W `(in, out)` frozen or trained, A `(in, r)` drawn
//! like a linear weight and B `(r, out)` zero, so the adapter starts as the identity change.
//! Inputs of any rank; the last dimension is `in`. Its tensors live in the [`ParamStore`] under
//! `{prefix}.weight`, `.bias`, `.lora_a`, `.lora_b`.

use candle_core::Tensor;

use super::error::Result;
use super::kernels::{linear, lora_linear};
use super::params::{Init, ParamStore};

/// A linear layer's names and sizes.
#[derive(Clone, Debug)]
pub struct Linear {
    weight: String,
    bias: String,
    lora: Option<(String, String)>,
}

impl Linear {
    /// Registers the layer's tensors in `store`: W ~ U(±1/√in) (PyTorch's default bound),
    /// b = 0, and with `lora_rank` Some(r) the adapter A ~ U(±1/√in), B = 0.
    pub fn register(
        store: &mut ParamStore,
        prefix: &str,
        in_dim: usize,
        out_dim: usize,
        lora_rank: Option<usize>,
        seed: u64,
    ) -> Result<Self> {
        let bound = 1.0 / (in_dim as f64).sqrt();
        let weight = format!("{prefix}.weight");
        let bias = format!("{prefix}.bias");
        store.add(&weight, &[in_dim, out_dim], Init::Uniform(bound), seed)?;
        store.add(&bias, &[out_dim], Init::Zeros, seed)?;
        let lora = match lora_rank {
            Some(rank) => {
                let a = format!("{prefix}.lora_a");
                let b = format!("{prefix}.lora_b");
                store.add(&a, &[in_dim, rank], Init::Uniform(bound), seed)?;
                store.add(&b, &[rank, out_dim], Init::Zeros, seed)?;
                Some((a, b))
            }
            None => None,
        };
        Ok(Self { weight, bias, lora })
    }

    /// y = x W + b (+ scale · x A B), on `x` of any rank (the fused ops take the rows as all
    /// but the last dimension, so no reshape enters the autograd graph).
    pub fn forward(&self, store: &ParamStore, x: &Tensor, lora_scale: f64) -> Result<Tensor> {
        let (weight, bias) = (store.get(&self.weight)?, store.get(&self.bias)?);
        let y = match &self.lora {
            Some((a, b)) => lora_linear(
                x,
                &weight,
                &bias,
                &store.get(a)?,
                &store.get(b)?,
                lora_scale,
            )?,
            None => linear(x, &weight, &bias)?,
        };
        Ok(y)
    }
}
