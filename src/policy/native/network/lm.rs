//! The LM over [visual; instruction; (state); queries] and φ_a, the action head: the forward
//! pass from the projected visual tokens to the chunks and the backward pass from the
//! chunks' gradient back into the projected tokens.

use super::super::gemm::{View, Write};
use super::super::layers::DenseStep;
use super::super::tensors::Tensors;
use super::super::vector;
use super::block::BlockActivations;
use super::{Gradients, Inputs, Network, Workspace};

impl Network {
    /// The LM over [visual; instruction; (state); queries] and φ_a.
    pub(super) fn lm_forward(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        inputs: &Inputs,
        work: &mut Workspace,
    ) {
        self.proprio_forward(tensors, steps, inputs, work);
        self.sequence_forward(tensors, inputs, work);
        self.lm_blocks_forward(tensors, steps, inputs, work);
        self.action_head_forward(tensors, steps, inputs, work);
    }

    /// The proprio tokens: each state through the proprio projector, the learned no-state
    /// token where a sample has none.
    fn proprio_forward(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        inputs: &Inputs,
        work: &mut Workspace,
    ) {
        let c = &self.config;
        let (b, width) = (work.samples.len(), c.lm_width);
        let isa = work.gemm.isa();
        if let (Some((missing, _, [f0, f1])), Some((states, _))) = (&self.proprio, &inputs.proprio)
        {
            let p = c.proprio_dim;
            let rows = &states[work.samples.start * p..work.samples.end * p];
            work.proprio_pre.resize(b * width, 0.0);
            steps[*f0].forward(
                &self.layers[*f0],
                tensors,
                0,
                View::rows(rows, b, p),
                &mut work.proprio_pre,
                width,
                &mut work.gemm,
            );
            work.proprio_post.resize(b * width, 0.0);
            vector::gelu(isa, &work.proprio_pre, &mut work.proprio_post);
            work.proprio_token.resize(b * width, 0.0);
            steps[*f1].forward(
                &self.layers[*f1],
                tensors,
                0,
                View::rows(&work.proprio_post, b, width),
                &mut work.proprio_token,
                width,
                &mut work.gemm,
            );
            let missing = tensors.get(missing);
            let present =
                &inputs.proprio.as_ref().map(|(_, p)| p).expect("states")[work.samples.clone()];
            for (token, &present) in work.proprio_token.chunks_exact_mut(width).zip(present) {
                if present == 0.0 {
                    token.copy_from_slice(missing);
                }
            }
        }
    }

    /// The LM's input rows per sample: the projected tokens, the instruction's embeddings,
    /// (the proprio token), the action queries, plus the positions.
    fn sequence_forward(&self, tensors: &Tensors, inputs: &Inputs, work: &mut Workspace) {
        let c = &self.config;
        let (b, n, width) = (work.samples.len(), c.num_patches(), c.lm_width);
        let (t, q, s) = (c.max_instruction_tokens, c.action_queries, self.sequence());
        let isa = work.gemm.isa();
        let embedding = tensors.get(&self.token_embedding);
        let queries = tensors.get(&self.queries);
        let positions = tensors.get(&self.lm_positions);
        let mut sequence = std::mem::take(&mut work.sequence);
        sequence.resize(b * s * width, 0.0);
        for (i, rows) in sequence.chunks_exact_mut(s * width).enumerate() {
            let sample = work.samples.start + i;
            rows[..n * width].copy_from_slice(&work.projected[i * n * width..(i + 1) * n * width]);
            for (k, &id) in inputs.token_ids[sample * t..(sample + 1) * t]
                .iter()
                .enumerate()
            {
                let id = id as usize;
                rows[(n + k) * width..(n + k + 1) * width]
                    .copy_from_slice(&embedding[id * width..(id + 1) * width]);
            }
            let mut row = n + t;
            if self.proprio.is_some() {
                rows[row * width..(row + 1) * width]
                    .copy_from_slice(&work.proprio_token[i * width..(i + 1) * width]);
                row += 1;
            }
            rows[row * width..(row + q) * width].copy_from_slice(queries);
            vector::add(isa, rows, positions);
        }
        work.sequence = sequence;
    }

    /// The LM's blocks over the sequence (the last one only for the query rows) and its final
    /// norm.
    fn lm_blocks_forward(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        inputs: &Inputs,
        work: &mut Workspace,
    ) {
        let b = work.samples.len();
        let (q, s) = (self.config.action_queries, self.sequence());
        let masks: Vec<&[f32]> = (work.samples.clone())
            .map(|sample| &inputs.key_mask[sample * s..(sample + 1) * s])
            .collect();
        work.lm
            .resize_with(self.lm.len(), BlockActivations::default);
        let depth = self.lm.len();
        for (i, block) in self.lm.iter().enumerate() {
            let (before, after) = work.lm.split_at_mut(i);
            let input = if i == 0 {
                &work.sequence
            } else {
                &before[i - 1].output
            };
            let queries_out = if i + 1 == depth { q } else { s };
            after[0].forward(
                self,
                block,
                tensors,
                steps,
                input,
                b,
                s,
                queries_out,
                &masks,
                &mut work.gemm,
            );
        }
        let last = &work.lm[depth - 1].output;
        work.lm_norm
            .forward(&self.lm_norm, tensors, last, b * q, &work.gemm);
    }

    /// φ_a on each sample's [query outputs; projected tokens; state; presence].
    fn action_head_forward(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        inputs: &Inputs,
        work: &mut Workspace,
    ) {
        let c = &self.config;
        let (b, n, width) = (work.samples.len(), c.num_patches(), c.lm_width);
        let q = c.action_queries;
        let isa = work.gemm.isa();
        // φ_a's input: per sample [query outputs; projected tokens; state; presence].
        let input_width = c.action_head_input();
        work.head_input.resize(b * input_width, 0.0);
        for (i, row) in work.head_input.chunks_exact_mut(input_width).enumerate() {
            let query_values = q * width;
            row[..query_values]
                .copy_from_slice(&work.lm_norm.output[i * query_values..(i + 1) * query_values]);
            if c.action_head_skip {
                let visual = n * width;
                row[query_values..query_values + visual]
                    .copy_from_slice(&work.projected[i * visual..(i + 1) * visual]);
                if let Some((states, present)) = &inputs.proprio {
                    let p = c.proprio_dim;
                    let sample = work.samples.start + i;
                    let start = query_values + visual;
                    row[start..start + p].copy_from_slice(&states[sample * p..(sample + 1) * p]);
                    row[start + p] = present[sample];
                }
            }
        }
        let [h0, h1] = [self.action_head[0], self.action_head[1]];
        let hidden = self.layers[h0].output;
        work.head_pre.resize(b * hidden, 0.0);
        steps[h0].forward(
            &self.layers[h0],
            tensors,
            0,
            View::rows(&work.head_input, b, input_width),
            &mut work.head_pre,
            hidden,
            &mut work.gemm,
        );
        work.head_post.resize(b * hidden, 0.0);
        vector::gelu(isa, &work.head_pre, &mut work.head_post);
        let out = self.layers[h1].output;
        work.chunks.resize(b * out, 0.0);
        steps[h1].forward(
            &self.layers[h1],
            tensors,
            0,
            View::rows(&work.head_post, b, hidden),
            &mut work.chunks,
            out,
            &mut work.gemm,
        );
    }

    /// φ_a and the LM backward; adds the projected tokens' gradient into `d_projected`.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn lm_backward(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        inputs: &Inputs,
        d_chunks: &[f32],
        d_projected: &mut [f32],
        work: &mut Workspace,
        gradients: &mut Gradients,
    ) {
        let head =
            self.action_head_backward(tensors, steps, d_chunks, d_projected, work, gradients);
        let d_stream = self.lm_blocks_backward(tensors, steps, &head.d_query_rows, work, gradients);
        let d_token = self.sequence_backward(inputs, &d_stream, d_projected, work, gradients);
        if let (Some((_, _, [f0, f1])), Some((states, _))) = (&self.proprio, &inputs.proprio) {
            let layers = [*f0, *f1];
            self.proprio_backward(tensors, steps, layers, states, &d_token, work, gradients);
        } else {
            work.d_head_hidden = head.d_post;
            work.d_head_hidden2 = head.d_pre;
        }
        work.d_proprio_token = d_token;
        work.d_lm_stream = d_stream;
        work.d_query_rows = head.d_query_rows;
        work.d_head_input = head.d_input;
    }

    /// φ_a's backward pass: its gradients, the skip's share of the projected tokens' gradient
    /// into `d_projected`, and the gradient of the query rows.
    fn action_head_backward(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        d_chunks: &[f32],
        d_projected: &mut [f32],
        work: &mut Workspace,
        gradients: &mut Gradients,
    ) -> HeadGradients {
        let c = &self.config;
        let (b, n, width) = (work.samples.len(), c.num_patches(), c.lm_width);
        let q = c.action_queries;
        let isa = work.gemm.isa();
        let [h0, h1] = [self.action_head[0], self.action_head[1]];
        let hidden = self.layers[h0].output;
        let input_width = c.action_head_input();
        let mut d_post = std::mem::take(&mut work.d_head_hidden);
        d_post.resize(b * hidden, 0.0);
        self.dense_backward(
            tensors,
            steps,
            h1,
            View::rows(&work.head_post, b, hidden),
            d_chunks,
            0,
            Some((&mut d_post, hidden, Write::Set)),
            &mut work.gemm,
            gradients,
        );
        let mut d_pre = std::mem::take(&mut work.d_head_hidden2);
        d_pre.resize(b * hidden, 0.0);
        vector::gelu_backward(isa, &work.head_pre, &d_post, &mut d_pre, false);
        let mut d_input = std::mem::take(&mut work.d_head_input);
        d_input.resize(b * input_width, 0.0);
        self.dense_backward(
            tensors,
            steps,
            h0,
            View::rows(&work.head_input, b, input_width),
            &d_pre,
            0,
            Some((&mut d_input, input_width, Write::Set)),
            &mut work.gemm,
            gradients,
        );
        let query_values = q * width;
        let mut d_query_rows = std::mem::take(&mut work.d_query_rows);
        d_query_rows.resize(b * query_values, 0.0);
        for (i, row) in d_input.chunks_exact(input_width).enumerate() {
            d_query_rows[i * query_values..(i + 1) * query_values]
                .copy_from_slice(&row[..query_values]);
            if c.action_head_skip {
                let visual = n * width;
                vector::add(
                    isa,
                    &mut d_projected[i * visual..(i + 1) * visual],
                    &row[query_values..query_values + visual],
                );
            }
        }
        HeadGradients {
            d_post,
            d_pre,
            d_input,
            d_query_rows,
        }
    }

    /// The LM backward, from its final norm on the query rows back to the sequence; returns
    /// the gradient of the sequence's rows.
    fn lm_blocks_backward(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        d_query_rows: &[f32],
        work: &mut Workspace,
        gradients: &mut Gradients,
    ) -> Vec<f32> {
        let (b, width) = (work.samples.len(), self.config.lm_width);
        let (q, s) = (self.config.action_queries, self.sequence());
        // The LM, from its final norm on the query rows back to the sequence.
        let mut d_stream = std::mem::take(&mut work.d_lm_stream);
        d_stream.resize(b * q * width, 0.0);
        let mut scratch = std::mem::take(&mut work.scratch);
        work.lm_norm.backward(
            &self.lm_norm,
            tensors,
            d_query_rows,
            &mut d_stream,
            false,
            &mut gradients.flat,
            &mut scratch,
            &work.gemm,
        );
        work.scratch = scratch;
        let depth = self.lm.len();
        for i in (0..depth).rev() {
            let queries_out = if i + 1 == depth { q } else { s };
            let mut acts = std::mem::take(&mut work.lm[i]);
            self.block_backward(
                &self.lm[i],
                tensors,
                steps,
                &mut acts,
                &d_stream,
                b,
                s,
                queries_out,
                true,
                work,
                gradients,
            );
            std::mem::swap(&mut d_stream, &mut acts.d_input);
            work.lm[i] = acts;
        }
        d_stream
    }

    /// The sequence rows' gradients: the projected tokens' into `d_projected`, the no-state
    /// token's and the queries' into `gradients`; returns the proprio tokens' gradient.
    fn sequence_backward(
        &self,
        inputs: &Inputs,
        d_stream: &[f32],
        d_projected: &mut [f32],
        work: &mut Workspace,
        gradients: &mut Gradients,
    ) -> Vec<f32> {
        let c = &self.config;
        let (b, n, width) = (work.samples.len(), c.num_patches(), c.lm_width);
        let (t, q, s) = (c.max_instruction_tokens, c.action_queries, self.sequence());
        let isa = work.gemm.isa();
        // The sequence's rows: projected tokens, (the proprio token), queries.
        let mut d_token = std::mem::take(&mut work.d_proprio_token);
        d_token.resize(b * width, 0.0);
        for (i, rows) in d_stream.chunks_exact(s * width).enumerate() {
            vector::add(
                isa,
                &mut d_projected[i * n * width..(i + 1) * n * width],
                &rows[..n * width],
            );
            let mut row = n + t;
            if let Some((missing, missing_trains, _)) = &self.proprio {
                let d = &rows[row * width..(row + 1) * width];
                let present = inputs
                    .proprio
                    .as_ref()
                    .map_or(0.0, |(_, p)| p[work.samples.start + i]);
                if present == 0.0 {
                    if *missing_trains {
                        vector::add(isa, &mut gradients.flat[missing.range()], d);
                    }
                    d_token[i * width..(i + 1) * width].fill(0.0);
                } else {
                    d_token[i * width..(i + 1) * width].copy_from_slice(d);
                }
                row += 1;
            }
            if self.train_queries {
                vector::add(
                    isa,
                    &mut gradients.flat[self.queries.range()],
                    &rows[row * width..(row + q) * width],
                );
            }
        }
        d_token
    }

    /// The proprio projector's backward pass (layers `[f0, f1]`) from the proprio tokens'
    /// gradient.
    #[allow(clippy::too_many_arguments)]
    fn proprio_backward(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        [f0, f1]: [usize; 2],
        states: &[f32],
        d_token: &[f32],
        work: &mut Workspace,
        gradients: &mut Gradients,
    ) {
        let c = &self.config;
        let (b, width) = (work.samples.len(), c.lm_width);
        let isa = work.gemm.isa();
        let p = c.proprio_dim;
        let mut d_hidden = std::mem::take(&mut work.d_head_hidden);
        d_hidden.resize(b * width, 0.0);
        self.dense_backward(
            tensors,
            steps,
            f1,
            View::rows(&work.proprio_post, b, width),
            d_token,
            0,
            Some((&mut d_hidden, width, Write::Set)),
            &mut work.gemm,
            gradients,
        );
        let mut d_pre = std::mem::take(&mut work.d_head_hidden2);
        d_pre.resize(b * width, 0.0);
        vector::gelu_backward(isa, &work.proprio_pre, &d_hidden, &mut d_pre, false);
        let rows = &states[work.samples.start * p..work.samples.end * p];
        self.dense_backward(
            tensors,
            steps,
            f0,
            View::rows(rows, b, p),
            &d_pre,
            0,
            None,
            &mut work.gemm,
            gradients,
        );
        work.d_head_hidden = d_hidden;
        work.d_head_hidden2 = d_pre;
    }
}

/// What φ_a's backward pass leaves: its hidden gradients (buffers kept between steps), the
/// gradient of its input and that of the query rows.
struct HeadGradients {
    d_post: Vec<f32>,
    d_pre: Vec<f32>,
    d_input: Vec<f32>,
    d_query_rows: Vec<f32>,
}
