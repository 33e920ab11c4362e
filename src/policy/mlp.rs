//! A plain MLP: linear layers with exact GELU and dropout between them (none after the last).
//! Used for the projector, the action head φ_a, the auxiliary head h_2D, the inverse-dynamics
//! model and the probes. `dims = [in, hidden…, out]`; tensors `{prefix}.fc{i}.*`.

use candle_core::Tensor;

use super::error::Result;
use super::kernels::gelu;
use super::linear::Linear;
use super::mode::{Mode, dropout};
use super::params::ParamStore;

/// Layers of one MLP.
#[derive(Clone, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
}

impl Mlp {
    /// Registers `dims.len() - 1` linear layers without LoRA.
    pub fn register(
        store: &mut ParamStore,
        prefix: &str,
        dims: &[usize],
        seed: u64,
    ) -> Result<Self> {
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, pair)| {
                Linear::register(
                    store,
                    &format!("{prefix}.fc{i}"),
                    pair[0],
                    pair[1],
                    None,
                    seed,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { layers })
    }

    /// fc → GELU → dropout(p) → … → fc.
    pub fn forward(
        &self,
        store: &ParamStore,
        x: &Tensor,
        dropout_p: f32,
        mode: &mut Mode<'_>,
    ) -> Result<Tensor> {
        let mut h = x.clone();
        for (i, layer) in self.layers.iter().enumerate() {
            h = layer.forward(store, &h, 0.0)?;
            if i + 1 < self.layers.len() {
                h = dropout(&gelu(&h)?, dropout_p, mode)?;
            }
        }
        Ok(h)
    }
}
