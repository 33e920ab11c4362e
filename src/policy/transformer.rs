//! A pre-norm transformer block (Vaswani et al. 2017; pre-LN as in ViT/GPT-2):
//! x ← x + Attn(LN₁(x)), x ← x + MLP(LN₂(x)), with multi-head scaled dot-product attention
//! softmax(q kᵀ / √d_h + mask) v and a GELU MLP. All four linear layers (fused qkv, attention
//! output, fc1, fc2) carry LoRA adapters. Also the affine layer norm shared by the model.
//! Tokens are `(batch, sequence, width)`; the additive key mask is `(batch, 1, 1, sequence)` (zeros where every key is visible).

use candle_core::Tensor;

use super::error::Result;
use super::kernels::{affine_layer_norm, attention, gelu};
use super::linear::Linear;
use super::params::{Init, ParamStore};

/// Layer-norm epsilon (PyTorch's default).
pub const LAYER_NORM_EPS: f64 = 1e-5;

/// An affine layer norm: `{prefix}.gamma`, `{prefix}.beta`.
#[derive(Clone, Debug)]
pub struct LayerNorm {
    gamma: String,
    beta: String,
}

impl LayerNorm {
    pub fn register(store: &mut ParamStore, prefix: &str, width: usize, seed: u64) -> Result<Self> {
        let norm = Self::names(prefix);
        store.add(&norm.gamma, &[width], Init::Ones, seed)?;
        store.add(&norm.beta, &[width], Init::Zeros, seed)?;
        Ok(norm)
    }

    pub fn names(prefix: &str) -> Self {
        Self {
            gamma: format!("{prefix}.gamma"),
            beta: format!("{prefix}.beta"),
        }
    }

    pub fn forward(&self, store: &ParamStore, x: &Tensor) -> Result<Tensor> {
        Ok(affine_layer_norm(
            x,
            &store.get(&self.gamma)?,
            &store.get(&self.beta)?,
            LAYER_NORM_EPS,
        )?)
    }
}

/// One transformer block's layers and sizes.
#[derive(Clone, Debug)]
pub struct TransformerBlock {
    norm1: LayerNorm,
    qkv: Linear,
    attention_out: Linear,
    norm2: LayerNorm,
    fc1: Linear,
    fc2: Linear,
    width: usize,
    heads: usize,
}

impl TransformerBlock {
    /// Registers the block's tensors (with LoRA of `lora_rank` on every linear layer).
    pub fn register(
        store: &mut ParamStore,
        prefix: &str,
        width: usize,
        heads: usize,
        mlp_ratio: usize,
        lora_rank: usize,
        seed: u64,
    ) -> Result<Self> {
        let hidden = width * mlp_ratio;
        let r = Some(lora_rank);
        Ok(Self {
            norm1: LayerNorm::register(store, &format!("{prefix}.norm1"), width, seed)?,
            qkv: Linear::register(store, &format!("{prefix}.qkv"), width, 3 * width, r, seed)?,
            attention_out: Linear::register(
                store,
                &format!("{prefix}.attention_out"),
                width,
                width,
                r,
                seed,
            )?,
            norm2: LayerNorm::register(store, &format!("{prefix}.norm2"), width, seed)?,
            fc1: Linear::register(store, &format!("{prefix}.fc1"), width, hidden, r, seed)?,
            fc2: Linear::register(store, &format!("{prefix}.fc2"), hidden, width, r, seed)?,
            width,
            heads,
        })
    }

    /// x + Attn(LN₁ x), then + MLP(LN₂ ·).
    pub fn forward(
        &self,
        store: &ParamStore,
        x: &Tensor,
        mask: &Tensor,
        lora_scale: f64,
    ) -> Result<Tensor> {
        let head_dim = self.width / self.heads;
        let h = self.norm1.forward(store, x)?;
        let qkv = self.qkv.forward(store, &h, lora_scale)?;
        let attention = attention(&qkv, mask, self.heads, 1.0 / (head_dim as f64).sqrt())?;
        let x = (x + self.attention_out.forward(store, &attention, lora_scale)?)?;
        let h = self.norm2.forward(store, &x)?;
        let h = gelu(&self.fc1.forward(store, &h, lora_scale)?)?;
        Ok((&x + self.fc2.forward(store, &h, lora_scale)?)?)
    }
}
