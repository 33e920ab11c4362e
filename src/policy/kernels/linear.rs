//! The linear layer y = x W + b, one gemm forward, gradients only for tracked operands.

use super::*;

// ---------------------------------------------------------------------------------------------
// Linear layer y = x W + b on x `(…, in)` (any rank; rows are all but the last dimension),
// W `(in, out)`, b `(out)`, one gemm with the bias as the initial destination. Backward:
// dx = g Wᵀ; dW = xᵀ g and db = Σ_rows g, each only when that argument is tracked by autograd
// (candle's own matmul backward always computes both operands' gradients, which for frozen
// weights is wasted work), each one gemm on the host buffers. Taking any rank saves the two
// reshape nodes around a 2-D op, each of which costs a zero-filled gradient buffer and an add in
// candle's backward pass.

struct LinearOp;

impl candle_core::CustomOp3 for LinearOp {
    fn name(&self) -> &'static str {
        "gra-linear"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let k = last_dim(l1);
        let rows = l1.shape().elem_count() / k.max(1);
        let (k2, n) = l2.shape().dims2()?;
        if k != k2 || l3.shape().elem_count() != n {
            candle_core::bail!(
                "linear: shapes {:?} {:?} {:?}",
                l1.dims(),
                l2.dims(),
                l3.dims()
            );
        }
        let out = float_storage!(s1, "linear", T => gemm_rows(
            slice::<T>(s1, l1)?,
            slice::<T>(s2, l2)?,
            slice::<T>(s3, l3)?,
            rows,
            k,
            n,
        ));
        Ok((out, Shape::from(with_last_dim(l1.dims(), n))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (k, n) = w.dims2()?;
        let rows = x.elem_count() / k.max(1);
        let (x_t, x_l) = storage_of(&x.detach())?;
        let (w_t, w_l) = storage_of(&w.detach())?;
        let (g_t, g_l) = storage_of(grad)?;
        let (x_s, w_s, g_s) = (
            x_t.storage_and_layout().0,
            w_t.storage_and_layout().0,
            g_t.storage_and_layout().0,
        );
        with_float!(x.dtype(), T => {
            let (xv, wv, gv) = (host::<T>(&x_s, &x_l)?, host::<T>(&w_s, &w_l)?, host::<T>(&g_s, &g_l)?);
            let dx = if x.track_op() {
                let mut dx = vec![T::from_f64(0.0); rows * k];
                gemm_into(&mut dx, gv, false, wv, true, (rows, n, k), 1.0, false);
                Some(tensor(dx, x.dims())?)
            } else {
                None
            };
            let dw = if w.track_op() {
                let mut dw = vec![T::from_f64(0.0); k * n];
                gemm_into(&mut dw, xv, true, gv, false, (k, rows, n), 1.0, false);
                Some(tensor(dw, w.dims())?)
            } else {
                None
            };
            let db = if b.track_op() {
                Some(tensor(column_sums(gv, n), b.dims())?)
            } else {
                None
            };
            Ok((dx, dw, db))
        })
    }
}

/// x W + b for `x` of any rank (the last dimension is `in`), differentiable in all three.
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor) -> Result<Tensor> {
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, LinearOp)
}
