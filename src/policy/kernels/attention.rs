//! Multi-head attention on the fused qkv projection, scale and key mask folded in; the
//! probabilities of the forward pass are kept for the backward pass.

use super::*;

// ---------------------------------------------------------------------------------------------
// Multi-head scaled dot-product attention in one op (Vaswani et al. 2017), on the fused qkv
// projection `(B, S, 3W)` (per token [q; k; v], each `H` heads of `D = W / H` values) and the
// additive key mask `(B, 1, 1, S)`: per batch and head, P = softmax(c · q kᵀ + m) over the keys,
// O = P v, written back token-major `(B, S, W)` with the heads side by side. Backward, with
// g = dO: dP = g vᵀ; dS = c · P ⊙ (dP − Σ_j dP ⊙ P); dq = dS k; dk = dSᵀ q; dv = Pᵀ g. P is kept
// from the forward pass. Replaces the reshape, permute, copy, three slices, two batched matmuls,
// the softmax and the transpose back (and, in the backward pass, a zero-padded buffer per slice)
// of the unfused path. Every inner loop runs along the head width or the keys, with sums in a
// fixed order.

struct AttentionOp {
    heads: usize,
    scale: f64,
    probabilities: std::sync::Mutex<Option<CpuStorage>>,
}

/// Sizes of one attention call: batch, sequence, heads, head width.
#[derive(Clone, Copy)]
struct AttentionSizes {
    batch: usize,
    sequence: usize,
    heads: usize,
    head_dim: usize,
}

impl AttentionSizes {
    /// The sizes of qkv `(B, S, 3W)` with `heads` heads, or an error naming the shapes when W
    /// does not split into them.
    fn of(qkv: &[usize], heads: usize) -> Result<Self> {
        match *qkv {
            [batch, sequence, three_width]
                if three_width % 3 == 0 && heads > 0 && (three_width / 3) % heads == 0 =>
            {
                Ok(Self {
                    batch,
                    sequence,
                    heads,
                    head_dim: three_width / 3 / heads,
                })
            }
            _ => candle_core::bail!("attention: qkv {qkv:?} with {heads} heads"),
        }
    }

    /// The (S, D) view of head `h`'s part `part` (0 q, 1 k, 2 v) of batch element `b` in qkv.
    fn qkv_view(&self, b: usize, h: usize, part: usize) -> View {
        let width = self.heads * self.head_dim;
        View::new(
            b * self.sequence * 3 * width + part * width + h * self.head_dim,
            (self.sequence, self.head_dim),
            (3 * width, 1),
        )
    }

    /// The (S, D) view of head `h` of batch element `b` in a `(B·S, W)` output.
    fn out_view(&self, b: usize, h: usize) -> View {
        let width = self.heads * self.head_dim;
        View::new(
            b * self.sequence * width + h * self.head_dim,
            (self.sequence, self.head_dim),
            (width, 1),
        )
    }

    /// The (S, S) view of the probabilities of batch element `b`, head `h`.
    fn p_view(&self, b: usize, h: usize) -> View {
        let s = self.sequence;
        View::new((b * self.heads + h) * s * s, (s, s), (s, 1))
    }
}

/// Returns (O `(B·S, W)`, P `(B, H, S, S)`).
fn attention_forward<T: Real>(
    qkv: &[T],
    mask: &[T],
    z: AttentionSizes,
    scale: f64,
) -> (Vec<T>, Vec<T>) {
    let s = z.sequence;
    let c = T::from_f64(scale);
    let zero = T::from_f64(0.0);
    let mut out = vec![zero; z.batch * s * z.heads * z.head_dim];
    let mut p = vec![zero; z.batch * z.heads * s * s];
    for b in 0..z.batch {
        let m = &mask[b * s..(b + 1) * s];
        for h in 0..z.heads {
            let pv = z.p_view(b, h);
            // Scores q kᵀ, then softmax(c · scores + m) row by row in place.
            gemm_views(
                &mut p,
                pv,
                qkv,
                z.qkv_view(b, h, 0),
                qkv,
                z.qkv_view(b, h, 1).t(),
                1.0,
                false,
            );
            for row in p[pv.offset..pv.offset + s * s].chunks_exact_mut(s) {
                let mut max = T::from_f64(f64::NEG_INFINITY);
                for (r, &mv) in row.iter_mut().zip(m) {
                    *r = *r * c + mv;
                    if *r > max {
                        max = *r;
                    }
                }
                let mut sum = zero;
                for r in row.iter_mut() {
                    *r = (*r - max).exp();
                    sum += *r;
                }
                for r in row.iter_mut() {
                    *r /= sum;
                }
            }
            gemm_views(
                &mut out,
                z.out_view(b, h),
                &p,
                pv,
                qkv,
                z.qkv_view(b, h, 2),
                1.0,
                false,
            );
        }
    }
    (out, p)
}

/// dqkv `(B·S, 3W)` from qkv, P and g = dO `(B·S, W)`.
fn attention_backward<T: Real>(
    qkv: &[T],
    p: &[T],
    g: &[T],
    z: AttentionSizes,
    scale: f64,
) -> Vec<T> {
    let s = z.sequence;
    let c = T::from_f64(scale);
    let zero = T::from_f64(0.0);
    let mut dqkv = vec![zero; qkv.len()];
    // dP, then dS, of one head `(S, S)`.
    let mut ds = vec![zero; s * s];
    let dsv = View::row_major(s, s);
    for b in 0..z.batch {
        for h in 0..z.heads {
            let pv = z.p_view(b, h);
            let gv = z.out_view(b, h);
            gemm_views(
                &mut ds,
                dsv,
                g,
                gv,
                qkv,
                z.qkv_view(b, h, 2).t(),
                1.0,
                false,
            );
            for (d_row, p_row) in ds
                .chunks_exact_mut(s)
                .zip(p[pv.offset..pv.offset + s * s].chunks_exact(s))
            {
                let mut dot = zero;
                for (&a, &pj) in d_row.iter().zip(p_row) {
                    dot += a * pj;
                }
                for (r, &pj) in d_row.iter_mut().zip(p_row) {
                    *r = c * pj * (*r - dot);
                }
            }
            gemm_views(
                &mut dqkv,
                z.qkv_view(b, h, 0),
                &ds,
                dsv,
                qkv,
                z.qkv_view(b, h, 1),
                1.0,
                false,
            );
            gemm_views(
                &mut dqkv,
                z.qkv_view(b, h, 1),
                &ds,
                dsv.t(),
                qkv,
                z.qkv_view(b, h, 0),
                1.0,
                false,
            );
            gemm_views(&mut dqkv, z.qkv_view(b, h, 2), p, pv.t(), g, gv, 1.0, false);
        }
    }
    dqkv
}

impl Kernel<2> for AttentionOp {
    const NAME: &'static str = "gra-attention";

    fn forward<T: Real>(
        &self,
        [qkv, mask]: [&[T]; 2],
        [qkv_layout, mask_layout]: [&Layout; 2],
    ) -> Result<(Vec<T>, Shape)> {
        let sizes = AttentionSizes::of(qkv_layout.dims(), self.heads)?;
        if mask_layout.shape().elem_count() != sizes.batch * sizes.sequence {
            candle_core::bail!(
                "attention: qkv {:?} with {} heads, mask {:?}",
                qkv_layout.dims(),
                self.heads,
                mask_layout.dims()
            );
        }
        let (out, p) = attention_forward(qkv, mask, sizes, self.scale);
        *self.probabilities.lock().expect("fused op lock") = Some(T::to_cpu_storage_owned(p));
        let width = sizes.heads * sizes.head_dim;
        Ok((out, Shape::from((sizes.batch, sizes.sequence, width))))
    }

    fn gradients<T: Real>(
        &self,
        [qkv, _mask]: [&Tensor; 2],
        [qkv_values, _]: [&[T]; 2],
        g: &[T],
    ) -> Result<[Option<Tensor>; 2]> {
        if !qkv.track_op() {
            return Ok([None, None]);
        }
        let sizes = AttentionSizes::of(qkv.dims(), self.heads)?;
        let p = self.probabilities.lock().expect("fused op lock");
        let Some(p) = p.as_ref() else {
            candle_core::bail!("attention: backward before forward");
        };
        let p = T::cpu_storage_as_slice(p)?;
        let dqkv = attention_backward(qkv_values, p, g, sizes, self.scale);
        Ok([Some(tensor(dqkv, qkv.dims())?), None])
    }
}

/// Multi-head attention of the fused projection `qkv` `(B, S, 3W)` under the additive key
/// mask `(B, 1, 1, S)` with `heads` heads and score scale `scale` (1/√D): `(B, S, W)`.
/// Differentiable in `qkv`.
pub fn attention(qkv: &Tensor, mask: &Tensor, heads: usize, scale: f64) -> Result<Tensor> {
    qkv.contiguous()?.apply_op2(
        &mask.detach().contiguous()?,
        Op(AttentionOp {
            heads,
            scale,
            probabilities: std::sync::Mutex::new(None),
        }),
    )
}
