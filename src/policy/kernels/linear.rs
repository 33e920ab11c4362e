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

impl Kernel<3> for LinearOp {
    const NAME: &'static str = "gra-linear";

    fn forward<T: Real>(
        &self,
        [x, w, b]: [&[T]; 3],
        [x_layout, w_layout, b_layout]: [&Layout; 3],
    ) -> Result<(Vec<T>, Shape)> {
        let k = last_dim(x_layout);
        let rows = x_layout.shape().elem_count() / k.max(1);
        let (k2, n) = w_layout.shape().dims2()?;
        if k != k2 || b_layout.shape().elem_count() != n {
            candle_core::bail!(
                "linear: shapes {:?} {:?} {:?}",
                x_layout.dims(),
                w_layout.dims(),
                b_layout.dims()
            );
        }
        let out = gemm_rows(x, w, b, rows, k, n);
        Ok((out, Shape::from(with_last_dim(x_layout.dims(), n))))
    }

    fn gradients<T: Real>(
        &self,
        [x, w, b]: [&Tensor; 3],
        [x_values, w_values, _]: [&[T]; 3],
        g: &[T],
    ) -> Result<[Option<Tensor>; 3]> {
        let (k, n) = w.dims2()?;
        let rows = x.elem_count() / k.max(1);
        let dx = x
            .track_op()
            .then(|| {
                tensor(
                    product(
                        Operand::of(g),
                        Operand::transposed(w_values),
                        (rows, n, k),
                        1.0,
                    ),
                    x.dims(),
                )
            })
            .transpose()?;
        let dw = w
            .track_op()
            .then(|| {
                tensor(
                    product(
                        Operand::transposed(x_values),
                        Operand::of(g),
                        (k, rows, n),
                        1.0,
                    ),
                    w.dims(),
                )
            })
            .transpose()?;
        let db = b
            .track_op()
            .then(|| tensor(column_sums(g, n), b.dims()))
            .transpose()?;
        Ok([dx, dw, db])
    }
}

/// x W + b for `x` of any rank (the last dimension is `in`), differentiable in all three.
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor) -> Result<Tensor> {
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, Op(LinearOp))
}
