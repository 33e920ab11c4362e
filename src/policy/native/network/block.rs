//! A transformer block (pre-norm attention and MLP, LoRA in its dense layers): what its
//! forward pass keeps for the backward pass, the forward pass and the backward pass.

use super::super::attention::Attention;
use super::super::gemm::{Gemm, View, Write};
use super::super::layers::{DenseStep, NormActivations};
use super::super::tensors::Tensors;
use super::super::vector;
use super::{Block, Gradients, Network, Workspace};

impl Network {
    /// A transformer block's backward pass from the gradient of its output rows; leaves the
    /// gradient of its input rows in `acts.d_input` when `needs_input`.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn block_backward(
        &self,
        block: &Block,
        tensors: &Tensors,
        steps: &[DenseStep],
        acts: &mut BlockActivations,
        d_out: &[f32],
        b: usize,
        rows_per_sample: usize,
        queries: usize,
        needs_input: bool,
        work: &mut Workspace,
        gradients: &mut Gradients,
    ) {
        let width = self.layers[block.qkv].input;
        let hidden = self.layers[block.fc1].output;
        let (all, query_rows) = (b * rows_per_sample, b * queries);
        let isa = work.gemm.isa();
        let mut d = std::mem::take(&mut acts.backward);
        d.mid.clear();
        d.mid.extend_from_slice(&d_out[..query_rows * width]);
        // MLP.
        d.post.resize(query_rows * hidden, 0.0);
        self.dense_backward(
            tensors,
            steps,
            block.fc2,
            View::rows(&acts.fc1_post, query_rows, hidden),
            d_out,
            0,
            Some((&mut d.post, hidden, Write::Set)),
            &mut work.gemm,
            gradients,
        );
        d.pre.resize(query_rows * hidden, 0.0);
        vector::gelu_backward(isa, &acts.fc1_pre, &d.post, &mut d.pre, false);
        d.h2.resize(query_rows * width, 0.0);
        self.dense_backward(
            tensors,
            steps,
            block.fc1,
            View::rows(&acts.norm2.output, query_rows, width),
            &d.pre,
            0,
            Some((&mut d.h2, width, Write::Set)),
            &mut work.gemm,
            gradients,
        );
        let mut scratch = std::mem::take(&mut work.scratch);
        acts.norm2.backward(
            &block.norm2,
            tensors,
            &d.h2,
            &mut d.mid,
            true,
            &mut gradients.flat,
            &mut scratch,
            &work.gemm,
        );
        // Attention output projection, then attention per sample.
        d.attention.resize(query_rows * width, 0.0);
        self.dense_backward(
            tensors,
            steps,
            block.out,
            View::rows(&acts.attention, query_rows, width),
            &d.mid,
            0,
            Some((&mut d.attention, width, Write::Set)),
            &mut work.gemm,
            gradients,
        );
        let attention = Attention {
            keys: rows_per_sample,
            queries,
            heads: block.heads,
            head_dim: width / block.heads,
        };
        d.q.resize(query_rows * width, 0.0);
        d.kv.resize(all * 2 * width, 0.0);
        d.scores.resize(attention.scratch_len(), 0.0);
        let probabilities = attention.probabilities_len();
        let (q_len, kv_len) = (queries * width, rows_per_sample * 2 * width);
        for i in 0..b {
            attention.backward(
                &mut work.gemm,
                &acts.q[i * q_len..(i + 1) * q_len],
                &acts.kv[i * kv_len..(i + 1) * kv_len],
                &acts.probabilities[i * probabilities..(i + 1) * probabilities],
                &d.attention[i * q_len..(i + 1) * q_len],
                &mut d.q[i * q_len..(i + 1) * q_len],
                &mut d.kv[i * kv_len..(i + 1) * kv_len],
                &mut d.scores,
            );
        }
        work.scratch = scratch;
        self.qkv_backward(
            block,
            tensors,
            steps,
            acts,
            &mut d,
            b,
            rows_per_sample,
            queries,
            needs_input,
            work,
            gradients,
        );
        acts.backward = d;
    }

    /// The rest of [`Self::block_backward`]: the fused qkv projection (q from the query rows,
    /// kv from every row) and, when `needs_input`, LN₁ and the residual into `acts.d_input`.
    #[allow(clippy::too_many_arguments)]
    fn qkv_backward(
        &self,
        block: &Block,
        tensors: &Tensors,
        steps: &[DenseStep],
        acts: &mut BlockActivations,
        d: &mut BlockGradients,
        b: usize,
        rows_per_sample: usize,
        queries: usize,
        needs_input: bool,
        work: &mut Workspace,
        gradients: &mut Gradients,
    ) {
        let width = self.layers[block.qkv].input;
        let (all, query_rows) = (b * rows_per_sample, b * queries);
        let first = rows_per_sample - queries;
        let full = queries == rows_per_sample;
        let isa = work.gemm.isa();
        let q_len = queries * width;
        let mut scratch = std::mem::take(&mut work.scratch);
        // The fused qkv projection: q from the query rows, kv from every row.
        let q_input: &[f32] = if full {
            &acts.norm1.output
        } else {
            &acts.q_input
        };
        let h1 = View::rows(&acts.norm1.output, all, width);
        d.h1.resize(all * width, 0.0);
        let target = needs_input.then_some((&mut d.h1[..], width, Write::Set));
        self.dense_backward_view(
            tensors,
            steps,
            block.qkv,
            h1,
            View::rows(&d.kv, all, 2 * width),
            1,
            target,
            &mut work.gemm,
            gradients,
        );
        let q_view = View::rows(q_input, query_rows, width);
        if full {
            let target = needs_input.then_some((&mut d.h1[..], width, Write::Add));
            self.dense_backward(
                tensors,
                steps,
                block.qkv,
                q_view,
                &d.q,
                0,
                target,
                &mut work.gemm,
                gradients,
            );
        } else {
            d.q_input.resize(query_rows * width, 0.0);
            let target = needs_input.then_some((&mut d.q_input[..], width, Write::Set));
            self.dense_backward(
                tensors,
                steps,
                block.qkv,
                q_view,
                &d.q,
                0,
                target,
                &mut work.gemm,
                gradients,
            );
            if needs_input {
                for i in 0..b {
                    let rows = &mut d.h1
                        [(i * rows_per_sample + first) * width..(i + 1) * rows_per_sample * width];
                    vector::add(isa, rows, &d.q_input[i * q_len..(i + 1) * q_len]);
                }
            }
        }
        if needs_input {
            acts.d_input.resize(all * width, 0.0);
            acts.norm1.backward(
                &block.norm1,
                tensors,
                &d.h1,
                &mut acts.d_input,
                false,
                &mut gradients.flat,
                &mut scratch,
                &work.gemm,
            );
            for i in 0..b {
                let rows = &mut acts.d_input
                    [(i * rows_per_sample + first) * width..(i + 1) * rows_per_sample * width];
                vector::add(isa, rows, &d.mid[i * q_len..(i + 1) * q_len]);
            }
        }
        work.scratch = scratch;
    }
}

/// A block's backward-pass buffers (kept between steps).
#[derive(Clone, Debug, Default)]
pub(super) struct BlockGradients {
    pub(super) mid: Vec<f32>,
    pub(super) post: Vec<f32>,
    pub(super) pre: Vec<f32>,
    pub(super) h2: Vec<f32>,
    pub(super) attention: Vec<f32>,
    pub(super) q: Vec<f32>,
    pub(super) kv: Vec<f32>,
    pub(super) scores: Vec<f32>,
    pub(super) h1: Vec<f32>,
    pub(super) q_input: Vec<f32>,
}

/// What one transformer block keeps of its forward pass.
#[derive(Clone, Debug, Default)]
pub(super) struct BlockActivations {
    pub(super) norm1: NormActivations,
    /// The normalised query rows (the last LM block; the full rows otherwise are norm1's).
    pub(super) q_input: Vec<f32>,
    pub(super) q: Vec<f32>,
    pub(super) kv: Vec<f32>,
    pub(super) probabilities: Vec<f32>,
    pub(super) attention: Vec<f32>,
    pub(super) attention_scratch: Vec<f32>,
    pub(super) mid: Vec<f32>,
    pub(super) norm2: NormActivations,
    pub(super) fc1_pre: Vec<f32>,
    pub(super) fc1_post: Vec<f32>,
    pub(super) output: Vec<f32>,
    /// The gradient of the block's input rows, after a backward pass that needed it.
    pub(super) d_input: Vec<f32>,
    pub(super) backward: BlockGradients,
}

impl BlockActivations {
    /// x + Attn(LN₁ x), then + MLP(LN₂ ·), for `b` samples of `rows_per_sample` input rows, the
    /// output for the last `queries` rows of each.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn forward(
        &mut self,
        network: &Network,
        block: &Block,
        tensors: &Tensors,
        steps: &[DenseStep],
        input: &[f32],
        b: usize,
        rows_per_sample: usize,
        queries: usize,
        masks: &[&[f32]],
        gemm: &mut Gemm,
    ) {
        let layers = &network.layers;
        let width = layers[block.qkv].input;
        let hidden = layers[block.fc1].output;
        let (all, query_rows) = (b * rows_per_sample, b * queries);
        let first = rows_per_sample - queries;
        let isa = gemm.isa();
        self.norm1.forward(&block.norm1, tensors, input, all, gemm);
        let full = queries == rows_per_sample;
        if !full {
            self.q_input.resize(query_rows * width, 0.0);
            for i in 0..b {
                let from = (i * rows_per_sample + first) * width;
                self.q_input[i * queries * width..(i + 1) * queries * width]
                    .copy_from_slice(&self.norm1.output[from..from + queries * width]);
            }
        }
        let q_input: &[f32] = if full {
            &self.norm1.output
        } else {
            &self.q_input
        };
        let qkv = &layers[block.qkv];
        self.q.resize(query_rows * width, 0.0);
        steps[block.qkv].forward(
            qkv,
            tensors,
            0,
            View::rows(q_input, query_rows, width),
            &mut self.q,
            width,
            gemm,
        );
        self.kv.resize(all * 2 * width, 0.0);
        steps[block.qkv].forward(
            qkv,
            tensors,
            1,
            View::rows(&self.norm1.output, all, width),
            &mut self.kv,
            2 * width,
            gemm,
        );
        let attention = Attention {
            keys: rows_per_sample,
            queries,
            heads: block.heads,
            head_dim: width / block.heads,
        };
        let probabilities = attention.probabilities_len();
        self.probabilities.resize(b * probabilities, 0.0);
        self.attention.resize(query_rows * width, 0.0);
        self.attention_scratch.resize(attention.scratch_len(), 0.0);
        for (i, mask) in masks.iter().enumerate().take(b) {
            attention.forward(
                gemm,
                &self.q[i * queries * width..(i + 1) * queries * width],
                &self.kv[i * rows_per_sample * 2 * width..(i + 1) * rows_per_sample * 2 * width],
                mask,
                &mut self.attention[i * queries * width..(i + 1) * queries * width],
                &mut self.probabilities[i * probabilities..(i + 1) * probabilities],
                &mut self.attention_scratch,
            );
        }
        self.mid.resize(query_rows * width, 0.0);
        steps[block.out].forward(
            &layers[block.out],
            tensors,
            0,
            View::rows(&self.attention, query_rows, width),
            &mut self.mid,
            width,
            gemm,
        );
        for i in 0..b {
            let from = (i * rows_per_sample + first) * width;
            vector::add(
                isa,
                &mut self.mid[i * queries * width..(i + 1) * queries * width],
                &input[from..from + queries * width],
            );
        }
        self.norm2
            .forward(&block.norm2, tensors, &self.mid, query_rows, gemm);
        self.fc1_pre.resize(query_rows * hidden, 0.0);
        steps[block.fc1].forward(
            &layers[block.fc1],
            tensors,
            0,
            View::rows(&self.norm2.output, query_rows, width),
            &mut self.fc1_pre,
            hidden,
            gemm,
        );
        self.fc1_post.resize(query_rows * hidden, 0.0);
        vector::gelu(isa, &self.fc1_pre, &mut self.fc1_post);
        self.output.resize(query_rows * width, 0.0);
        steps[block.fc2].forward(
            &layers[block.fc2],
            tensors,
            0,
            View::rows(&self.fc1_post, query_rows, hidden),
            &mut self.output,
            width,
            gemm,
        );
        vector::add(isa, &mut self.output, &self.mid);
    }
}
