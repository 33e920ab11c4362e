//! h_2D, the auxiliary waypoint head, on the mean of the projected visual tokens: its forward
//! pass with the batch's dropout factors and its backward pass into the projected tokens.

use super::super::gemm::{View, Write};
use super::super::layers::DenseStep;
use super::super::tensors::Tensors;
use super::super::vector;
use super::{Gradients, Inputs, Network, Workspace};

impl Network {
    /// h_2D on the mean of the projected tokens, with the batch's dropout factors.
    pub(super) fn aux_forward(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        inputs: &Inputs,
        work: &mut Workspace,
    ) {
        let c = &self.config;
        let (b, n, width) = (work.samples.len(), c.num_patches(), c.lm_width);
        work.pooled.resize(b * width, 0.0);
        for (pooled, tokens) in work
            .pooled
            .chunks_exact_mut(width)
            .zip(work.projected.chunks_exact(n * width))
        {
            vector::mean_of_rows(work.gemm.isa(), tokens, pooled);
        }
        let count = self.aux_head.len();
        work.aux_pre.resize_with(count, Vec::new);
        work.aux_post.resize_with(count - 1, Vec::new);
        for (l, &id) in self.aux_head.iter().enumerate() {
            let layer = &self.layers[id];
            let input: &[f32] = if l == 0 {
                &work.pooled
            } else {
                &work.aux_post[l - 1]
            };
            let mut pre = std::mem::take(&mut work.aux_pre[l]);
            pre.resize(b * layer.output, 0.0);
            steps[id].forward(
                layer,
                tensors,
                0,
                View::rows(input, b, layer.input),
                &mut pre,
                layer.output,
                &mut work.gemm,
            );
            if l + 1 < count {
                let mut post = std::mem::take(&mut work.aux_post[l]);
                post.resize(pre.len(), 0.0);
                vector::gelu(work.gemm.isa(), &pre, &mut post);
                if let Some(factors) = inputs.dropout.get(l) {
                    let rows = &factors
                        [work.samples.start * layer.output..work.samples.end * layer.output];
                    vector::multiply(work.gemm.isa(), &mut post, rows);
                }
                work.aux_post[l] = post;
            }
            work.aux_pre[l] = pre;
        }
    }

    /// h_2D's backward pass; adds the projected tokens' gradient (the mean's) into `d_projected`.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn aux_backward(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        inputs: &Inputs,
        d_aux: &[f32],
        d_projected: &mut [f32],
        work: &mut Workspace,
        gradients: &mut Gradients,
    ) {
        let c = &self.config;
        let (b, n, width) = (work.samples.len(), c.num_patches(), c.lm_width);
        let isa = work.gemm.isa();
        let count = self.aux_head.len();
        let mut d_out = d_aux.to_vec();
        for l in (0..count).rev() {
            let id = self.aux_head[l];
            let layer = &self.layers[id];
            let input: Vec<f32> = if l == 0 {
                std::mem::take(&mut work.pooled)
            } else {
                std::mem::take(&mut work.aux_post[l - 1])
            };
            let mut d_in = vec![0f32; b * layer.input];
            self.dense_backward(
                tensors,
                steps,
                id,
                View::rows(&input, b, layer.input),
                &d_out,
                0,
                Some((&mut d_in, layer.input, Write::Set)),
                &mut work.gemm,
                gradients,
            );
            if l == 0 {
                work.pooled = input
            } else {
                work.aux_post[l - 1] = input
            }
            if l > 0 {
                // Through the dropout factors and the GELU of the layer below.
                let below = self.layers[self.aux_head[l - 1]].output;
                if let Some(factors) = inputs.dropout.get(l - 1) {
                    let rows = &factors[work.samples.start * below..work.samples.end * below];
                    vector::multiply(isa, &mut d_in, rows);
                }
                let mut d_pre = vec![0f32; d_in.len()];
                vector::gelu_backward(isa, &work.aux_pre[l - 1], &d_in, &mut d_pre, false);
                d_out = d_pre;
            } else {
                d_out = d_in;
            }
        }
        // d pooled → every token, divided by N.
        let count = n as f32;
        for (tokens, d) in d_projected
            .chunks_exact_mut(n * width)
            .zip(d_out.chunks_exact(width))
        {
            for token in tokens.chunks_exact_mut(width) {
                for (t, &g) in token.iter_mut().zip(d) {
                    *t += g / count;
                }
            }
        }
    }
}
