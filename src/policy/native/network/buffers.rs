//! One shard's buffers: the activations its forward pass keeps for the backward pass, its
//! scratch, and its gradients.

use super::super::gemm::Gemm;
use super::super::layers::{Dense, NormActivations};
use super::super::tensors::{Slot, Tensors};
use super::super::vector;
use super::block::BlockActivations;
use super::{Heads, Network};

/// One shard's buffers: activations kept for the backward pass and its scratch, reused across
/// steps (allocated by the first).
#[derive(Debug)]
pub struct Workspace {
    pub gemm: Gemm,
    pub(super) samples: std::ops::Range<usize>,
    pub(super) heads: Heads,
    pub(super) embedded: Vec<f32>,
    pub(super) vision: Vec<BlockActivations>,
    pub(super) vision_norm: NormActivations,
    pub(super) projector_pre: Vec<f32>,
    pub(super) projector_post: Vec<f32>,
    pub(super) projected: Vec<f32>,
    pub(super) pooled: Vec<f32>,
    pub(super) aux_pre: Vec<Vec<f32>>,
    pub(super) aux_post: Vec<Vec<f32>>,
    pub(super) proprio_pre: Vec<f32>,
    pub(super) proprio_post: Vec<f32>,
    pub(super) proprio_token: Vec<f32>,
    pub(super) sequence: Vec<f32>,
    pub(super) lm: Vec<BlockActivations>,
    pub(super) lm_norm: NormActivations,
    pub(super) head_input: Vec<f32>,
    pub(super) head_pre: Vec<f32>,
    pub(super) head_post: Vec<f32>,
    pub(super) chunks: Vec<f32>,
    pub(super) d_projected: Vec<f32>,
    pub(super) d_hidden: Vec<f32>,
    pub(super) d_hidden2: Vec<f32>,
    pub(super) d_stream: Vec<f32>,
    pub(super) d_normed: Vec<f32>,
    pub(super) d_head_hidden: Vec<f32>,
    pub(super) d_head_hidden2: Vec<f32>,
    pub(super) d_head_input: Vec<f32>,
    pub(super) d_query_rows: Vec<f32>,
    pub(super) d_lm_stream: Vec<f32>,
    pub(super) d_proprio_token: Vec<f32>,
    pub(super) scratch: Vec<f32>,
}

impl Workspace {
    pub fn new(gemm: Gemm) -> Self {
        Self {
            gemm,
            samples: 0..0,
            heads: Heads {
                action: false,
                aux: false,
            },
            embedded: Vec::new(),
            vision: Vec::new(),
            vision_norm: NormActivations::default(),
            projector_pre: Vec::new(),
            projector_post: Vec::new(),
            projected: Vec::new(),
            pooled: Vec::new(),
            aux_pre: Vec::new(),
            aux_post: Vec::new(),
            proprio_pre: Vec::new(),
            proprio_post: Vec::new(),
            proprio_token: Vec::new(),
            sequence: Vec::new(),
            lm: Vec::new(),
            lm_norm: NormActivations::default(),
            head_input: Vec::new(),
            head_pre: Vec::new(),
            head_post: Vec::new(),
            chunks: Vec::new(),
            d_projected: Vec::new(),
            d_hidden: Vec::new(),
            d_hidden2: Vec::new(),
            d_stream: Vec::new(),
            d_normed: Vec::new(),
            d_head_hidden: Vec::new(),
            d_head_hidden2: Vec::new(),
            d_head_input: Vec::new(),
            d_query_rows: Vec::new(),
            d_lm_stream: Vec::new(),
            d_proprio_token: Vec::new(),
            scratch: Vec::new(),
        }
    }

    /// The last forward's chunks `(b, L·7)`.
    pub fn chunks(&self) -> &[f32] {
        &self.chunks
    }

    /// The last forward's h_2D outputs `(b, aux_output_dim)`.
    pub fn aux(&self) -> &[f32] {
        self.aux_pre.last().map_or(&[], Vec::as_slice)
    }

    /// The last forward's visual tokens after φ_v's final norm `(b·N, vision_width)`.
    pub fn visual(&self) -> &[f32] {
        &self.vision_norm.output
    }

    /// The last forward's projected visual tokens `(b·N, lm_width)`.
    pub fn projected(&self) -> &[f32] {
        &self.projected
    }
}

/// One shard's gradients: a buffer in the layout of [`Tensors::values`] (each trainable tensor
/// at its slot) and dW_eff per dense layer whose adapter trains.
#[derive(Clone, Debug, Default)]
pub struct Gradients {
    pub flat: Vec<f32>,
    pub effective: Vec<Vec<f32>>,
}

impl Gradients {
    /// Zeroed gradients for `network` over `tensors`.
    pub fn new(network: &Network, tensors: &Tensors) -> Self {
        let effective = network
            .layers
            .iter()
            .map(|l| {
                if l.train_lora {
                    vec![0f32; l.input * l.output]
                } else {
                    Vec::new()
                }
            })
            .collect();
        Self {
            flat: vec![0f32; tensors.values.len()],
            effective,
        }
    }

    /// Zeroes the gradients a pass adds into (biases, action queries, the no-state token,
    /// norms): `accumulated`, from [`Network::accumulated_slots`]. Weight gradients and dW_eff
    /// are written whole by every pass.
    pub fn zero(&mut self, accumulated: &[Slot]) {
        for slot in accumulated {
            self.flat[slot.range()].fill(0.0);
        }
    }

    /// Adds `other` into these (the shards' reduction, in shard order).
    pub fn add(&mut self, other: &Gradients, trainable: &[Slot], isa: super::super::isa::Isa) {
        for slot in trainable {
            vector::add(isa, &mut self.flat[slot.range()], &other.flat[slot.range()]);
        }
        for (mine, theirs) in self.effective.iter_mut().zip(&other.effective) {
            vector::add(isa, mine, theirs);
        }
    }

    /// Where a dense layer's weight gradient goes (dW_eff when its adapter trains, its weight's
    /// slot otherwise) and its bias gradient's slot when its base trains.
    pub(super) fn dense(&mut self, layer: &Dense, id: usize) -> (&mut [f32], Option<&mut [f32]>) {
        let bias = layer.bias.range();
        if layer.train_lora {
            let d_bias = layer.train_base.then(|| &mut self.flat[bias]);
            (&mut self.effective[id], d_bias)
        } else {
            let weight = layer.weight.range();
            let (low, high) = self.flat.split_at_mut(weight.start.max(bias.start));
            if weight.start < bias.start {
                (&mut low[weight], Some(&mut high[..bias.len()]))
            } else {
                (&mut high[..weight.len()], Some(&mut low[bias]))
            }
        }
    }
}
