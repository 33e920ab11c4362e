//! Test-only reference kernels: plain softmax and masked softmax over the last dimension,
//! with their backward passes, against which the fused attention is checked.

use super::*;

// ---------------------------------------------------------------------------------------------
// Softmax over the last dimension: y_i = exp(x_i − max x) / Σ_j exp(x_j − max x);
// backward dx_i = y_i (g_i − Σ_j g_j y_j).

struct Softmax;
struct SoftmaxBackward;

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

impl CustomOp1 for Softmax {
    fn name(&self) -> &'static str {
        "gra-softmax-last-dim"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let n = last_dim(layout);
        let out =
            float_storage!(storage, "softmax", T => softmax_rows(slice::<T>(storage, layout)?, n));
        Ok((out, layout.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let grad = res.apply_op2_no_bwd(&grad_res.contiguous()?, &SoftmaxBackward)?;
        Ok(Some(grad))
    }
}

impl CustomOp2 for SoftmaxBackward {
    fn name(&self) -> &'static str {
        "gra-softmax-last-dim-backward"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let n = last_dim(l1);
        let out = float_storage!(s1, "softmax backward", T => softmax_backward_rows(
            slice::<T>(s1, l1)?,
            slice::<T>(s2, l2)?,
            n,
        ));
        Ok((out, l1.shape().clone()))
    }
}

/// Softmax over the last dimension, differentiable (the reference for the masked softmax).
pub fn softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Softmax)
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

impl CustomOp2 for MaskedSoftmax {
    fn name(&self) -> &'static str {
        "gra-masked-softmax"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (batch, heads, rows, n) = l1.shape().dims4()?;
        if l2.shape().elem_count() != batch * n || rows != n {
            candle_core::bail!(
                "masked softmax: mask {:?} for scores {:?}",
                l2.dims(),
                l1.dims()
            );
        }
        let per_batch = heads * rows;
        let out = float_storage!(s1, "masked softmax", T => masked_softmax_rows(
            slice::<T>(s1, l1)?,
            slice::<T>(s2, l2)?,
            n,
            per_batch,
            self.scale,
        ));
        Ok((out, l1.shape().clone()))
    }

    fn bwd(
        &self,
        _scores: &Tensor,
        _mask: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let ds = res.apply_op2_no_bwd(
            &grad.contiguous()?,
            &MaskedSoftmaxBackward { scale: self.scale },
        )?;
        Ok((Some(ds), None))
    }
}

impl CustomOp2 for MaskedSoftmaxBackward {
    fn name(&self) -> &'static str {
        "gra-masked-softmax-backward"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        fn run<T: Real>(y: &[T], g: &[T], n: usize, scale: f64) -> Vec<T> {
            let c = T::from_f64(scale);
            let mut out = softmax_backward_rows(y, g, n);
            for v in out.iter_mut() {
                *v *= c;
            }
            out
        }
        let n = last_dim(l1);
        let out = float_storage!(s1, "masked softmax backward", T => run(
            slice::<T>(s1, l1)?,
            slice::<T>(s2, l2)?,
            n,
            self.scale,
        ));
        Ok((out, l1.shape().clone()))
    }
}

/// softmax(scale · scores + mask) over the last dimension; scores `(B, H, S, S)`, mask
/// `(B, 1, 1, S)` additive (0 keeps, a large negative drops). Differentiable in the scores.
/// The reference for the fused attention.
pub fn masked_softmax(scores: &Tensor, mask: &Tensor, scale: f64) -> Result<Tensor> {
    scores
        .contiguous()?
        .apply_op2(&mask.detach().contiguous()?, MaskedSoftmax { scale })
}
