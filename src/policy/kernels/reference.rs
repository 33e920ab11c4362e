//! Test-only reference kernels: plain softmax and masked softmax over the last dimension,
//! with their backward passes, against which the fused attention is checked.

use super::*;

// ---------------------------------------------------------------------------------------------
// Softmax over the last dimension: y_i = exp(x_i − max x) / Σ_j exp(x_j − max x);
// backward dx_i = y_i (g_i − Σ_j g_j y_j).

#[derive(Clone, Copy)]
struct Softmax;

fn softmax_rows<T: Real>(x: &[T], n: usize) -> Vec<T> {
    let mut out = vec![T::from_f64(0.0); x.len()];
    for (row, out_row) in x.chunks_exact(n).zip(out.chunks_exact_mut(n)) {
        let mut max = row[0];
        for &v in row {
            if v > max {
                max = v;
            }
        }
        let mut sum = T::from_f64(0.0);
        for (o, &v) in out_row.iter_mut().zip(row) {
            *o = (v - max).exp();
            sum += *o;
        }
        for o in out_row.iter_mut() {
            *o /= sum;
        }
    }
    out
}

fn softmax_backward_rows<T: Real>(y: &[T], g: &[T], n: usize) -> Vec<T> {
    let mut out = vec![T::from_f64(0.0); y.len()];
    for ((y_row, g_row), out_row) in y
        .chunks_exact(n)
        .zip(g.chunks_exact(n))
        .zip(out.chunks_exact_mut(n))
    {
        let mut dot = T::from_f64(0.0);
        for (&a, &b) in y_row.iter().zip(g_row) {
            dot += a * b;
        }
        for ((o, &a), &b) in out_row.iter_mut().zip(y_row).zip(g_row) {
            *o = a * (b - dot);
        }
    }
    out
}

impl RowOp for Softmax {
    const NAME: &'static str = "gra-softmax-last-dim";
    const BACKWARD_NAME: &'static str = "gra-softmax-last-dim-backward";
    const BACKWARD_READS_OUTPUT: bool = true;

    fn rows<T: Real>(&self, x: &[T], width: usize) -> Vec<T> {
        softmax_rows(x, width)
    }

    fn backward_rows<T: Real>(&self, y: &[T], g: &[T], width: usize) -> Vec<T> {
        softmax_backward_rows(y, g, width)
    }
}

/// Softmax over the last dimension, differentiable (the reference for the masked softmax).
pub fn softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Op(Rows(Softmax)))
}

// ---------------------------------------------------------------------------------------------
// Attention softmax with the score scale and the key mask folded in:
// y = softmax(c · s + m) over the last dimension, s `(B, H, S, S)`, m `(B, 1, 1, S)` additive;
// backward ds = c · y (g − Σ g y). The mask takes no gradient. Saves the scale and broadcast-add
// ops and, above all, candle's reduction of the mask's (unused) broadcast gradient.

struct MaskedSoftmax {
    scale: f64,
}
struct MaskedSoftmaxBackward {
    scale: f64,
}

fn masked_softmax_rows<T: Real>(
    s: &[T],
    mask: &[T],
    n: usize,
    rows_per_batch: usize,
    scale: f64,
) -> Vec<T> {
    let c = T::from_f64(scale);
    let mut out = Vec::with_capacity(s.len());
    for (r, row) in s.chunks_exact(n).enumerate() {
        let m = &mask[(r / rows_per_batch) * n..(r / rows_per_batch + 1) * n];
        let start = out.len();
        let mut max = T::from_f64(f64::NEG_INFINITY);
        for (&v, &mv) in row.iter().zip(m) {
            let z = v * c + mv;
            out.push(z);
            if z > max {
                max = z;
            }
        }
        let mut sum = T::from_f64(0.0);
        for z in out[start..].iter_mut() {
            *z = (*z - max).exp();
            sum += *z;
        }
        for z in out[start..].iter_mut() {
            *z /= sum;
        }
    }
    out
}

impl Kernel<2> for MaskedSoftmax {
    const NAME: &'static str = "gra-masked-softmax";

    fn forward<T: Real>(
        &self,
        [scores, mask]: [&[T]; 2],
        [scores_layout, mask_layout]: [&Layout; 2],
    ) -> Result<(Vec<T>, Shape)> {
        let (batch, heads, rows, n) = scores_layout.shape().dims4()?;
        if mask_layout.shape().elem_count() != batch * n || rows != n {
            candle_core::bail!(
                "masked softmax: mask {:?} for scores {:?}",
                mask_layout.dims(),
                scores_layout.dims()
            );
        }
        let out = masked_softmax_rows(scores, mask, n, heads * rows, self.scale);
        Ok((out, scores_layout.shape().clone()))
    }

    fn backward(
        &self,
        _args: [&Tensor; 2],
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<[Option<Tensor>; 2]> {
        let backward = Op(MaskedSoftmaxBackward { scale: self.scale });
        let ds = res
            .contiguous()?
            .apply_op2_no_bwd(&grad.contiguous()?, &backward)?;
        Ok([Some(ds), None])
    }
}

impl Kernel<2> for MaskedSoftmaxBackward {
    const NAME: &'static str = "gra-masked-softmax-backward";

    /// ds = c · y (g − Σ g y): the plain softmax backward pass, scaled.
    fn forward<T: Real>(
        &self,
        [y, g]: [&[T]; 2],
        [layout, _]: [&Layout; 2],
    ) -> Result<(Vec<T>, Shape)> {
        let c = T::from_f64(self.scale);
        let mut out = softmax_backward_rows(y, g, last_dim(layout));
        for v in out.iter_mut() {
            *v *= c;
        }
        Ok((out, layout.shape().clone()))
    }
}

/// softmax(scale · scores + mask) over the last dimension; scores `(B, H, S, S)`, mask
/// `(B, 1, 1, S)` additive (0 keeps, a large negative drops). Differentiable in the scores.
/// The reference for the fused attention.
pub fn masked_softmax(scores: &Tensor, mask: &Tensor, scale: f64) -> Result<Tensor> {
    scores
        .contiguous()?
        .apply_op2(&mask.detach().contiguous()?, Op(MaskedSoftmax { scale }))
}
