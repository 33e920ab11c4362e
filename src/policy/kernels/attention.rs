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

/// A strided matrix view into a slice: element (i, j) at `offset + i·row_stride + j·column_stride`.
#[derive(Clone, Copy)]
struct View {
    offset: usize,
    rows: usize,
    columns: usize,
    row_stride: usize,
    column_stride: usize,
}

impl View {
    fn new(
        offset: usize,
        (rows, columns): (usize, usize),
        (row_stride, column_stride): (usize, usize),
    ) -> Self {
        Self {
            offset,
            rows,
            columns,
            row_stride,
            column_stride,
        }
    }

    /// The same elements read as the transpose.
    fn t(self) -> Self {
        Self::new(
            self.offset,
            (self.columns, self.rows),
            (self.column_stride, self.row_stride),
        )
    }

    /// Panics unless every element lies inside a slice of `len`.
    fn check(&self, len: usize) {
        let last = self.offset
            + self.rows.saturating_sub(1) * self.row_stride
            + self.columns.saturating_sub(1) * self.column_stride;
        assert!(
            self.rows > 0 && self.columns > 0 && last < len,
            "strided view out of bounds"
        );
    }
}

/// dst[dv] = (dst[dv] if `accumulate`) + alpha · lhs[lv] · rhs[rv] on strided views; `dst` must
/// not be `lhs` or `rhs` (the borrows guarantee it).
#[allow(clippy::too_many_arguments)]
fn gemm_views<T: Real>(
    dst: &mut [T],
    dv: View,
    lhs: &[T],
    lv: View,
    rhs: &[T],
    rv: View,
    alpha: f64,
    accumulate: bool,
) {
    assert!(dv.rows == lv.rows && lv.columns == rv.rows && rv.columns == dv.columns);
    dv.check(dst.len());
    lv.check(lhs.len());
    rv.check(rhs.len());
    // SAFETY: `check` proved that every element each view addresses lies inside its slice, and
    // `dst` is a unique borrow, so it overlaps neither operand.
    unsafe {
        gemm::gemm(
            dv.rows,
            dv.columns,
            lv.columns,
            dst.as_mut_ptr().add(dv.offset),
            dv.column_stride as isize,
            dv.row_stride as isize,
            accumulate,
            lhs.as_ptr().add(lv.offset),
            lv.column_stride as isize,
            lv.row_stride as isize,
            rhs.as_ptr().add(rv.offset),
            rv.column_stride as isize,
            rv.row_stride as isize,
            T::from_f64(1.0),
            T::from_f64(alpha),
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

impl AttentionSizes {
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
    let dsv = View::new(0, (s, s), (s, 1));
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

impl CustomOp2 for AttentionOp {
    fn name(&self) -> &'static str {
        "gra-attention"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (batch, sequence, three_width) = l1.shape().dims3()?;
        let width = three_width / 3;
        if three_width % 3 != 0
            || width % self.heads != 0
            || l2.shape().elem_count() != batch * sequence
        {
            candle_core::bail!(
                "attention: qkv {:?} with {} heads, mask {:?}",
                l1.dims(),
                self.heads,
                l2.dims()
            );
        }
        let sizes = AttentionSizes {
            batch,
            sequence,
            heads: self.heads,
            head_dim: width / self.heads,
        };
        let (out, p) = with_float!(storage_dtype(s1), T => {
            let (out, p) = attention_forward(slice::<T>(s1, l1)?, slice::<T>(s2, l2)?, sizes, self.scale);
            (T::to_cpu_storage_owned(out), T::to_cpu_storage_owned(p))
        });
        *self.probabilities.lock().expect("fused op lock") = Some(p);
        Ok((out, Shape::from((batch, sequence, width))))
    }

    fn bwd(
        &self,
        qkv: &Tensor,
        _mask: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        if !qkv.track_op() {
            return Ok((None, None));
        }
        let (batch, sequence, three_width) = qkv.dims3()?;
        let sizes = AttentionSizes {
            batch,
            sequence,
            heads: self.heads,
            head_dim: three_width / 3 / self.heads,
        };
        let (q_t, q_l) = storage_of(&qkv.detach())?;
        let (g_t, g_l) = storage_of(grad)?;
        let (q_s, g_s) = (q_t.storage_and_layout().0, g_t.storage_and_layout().0);
        let p = self.probabilities.lock().expect("fused op lock");
        let Some(p) = p.as_ref() else {
            candle_core::bail!("attention: backward before forward");
        };
        with_float!(qkv.dtype(), T => {
            let dqkv = attention_backward(
                host::<T>(&q_s, &q_l)?,
                T::cpu_storage_as_slice(p)?,
                host::<T>(&g_s, &g_l)?,
                sizes,
                self.scale,
            );
            Ok((Some(tensor(dqkv, qkv.dims())?), None))
        })
    }
}

/// Multi-head attention of the fused projection `qkv` `(B, S, 3W)` under the additive key
/// mask `(B, 1, 1, S)` with `heads` heads and score scale `scale` (1/√D): `(B, S, W)`.
/// Differentiable in `qkv`.
pub fn attention(qkv: &Tensor, mask: &Tensor, heads: usize, scale: f64) -> Result<Tensor> {
    qkv.contiguous()?.apply_op2(
        &mask.detach().contiguous()?,
        AttentionOp {
            heads,
            scale,
            probabilities: std::sync::Mutex::new(None),
        },
    )
}
