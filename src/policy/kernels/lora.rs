//! The LoRA linear layer y = x (W + s A B) + b, and its variant with a frozen base whose
//! folded weight is kept for the backward pass.

use super::*;

// ---------------------------------------------------------------------------------------------
// LoRA linear layer y = x W + b + s (x A) B, x `(…, in)`, A `(in, r)`, B `(r, out)`.
//
// With a frozen base (W and b untracked: every fine-tuning procedure) the op takes (x, A, B)
// and holds W and b itself, so nothing is packed per step; the forward pass folds the adapter
// into the weight, W' = W + s A B (in·r·out multiply-adds, fewer than the rows·r·(in + out) of
// applying it to the activations), then y = x W' + b is one gemm. Backward, with h = g Bᵀ:
// dx = g W'ᵀ (the same sum as g Wᵀ + s h Aᵀ, reassociated); dA = s xᵀ h; dB = s (x A)ᵀ g.
//
// With a trained base (pre-training, where W and b train and the adapters are frozen) W and b
// are packed as `[W; b]` `(in + 1, out)` and the adapter as `[vec A; vec B]`, since a candle
// custom op takes at most three tensors; the backward pass is the same formulas plus
// d[W; b] = [xᵀ g; Σ_rows g].

/// The frozen-base op; `folded` keeps W' from the forward pass for dx.
struct LoraAdapterOp {
    weight: Tensor,
    bias: Tensor,
    scale: f64,
    folded: std::sync::Mutex<Option<CpuStorage>>,
}

/// W' = W + s A B, `(k, n)`.
fn fold_adapter<T: Real>(
    w: &[T],
    a: &[T],
    bm: &[T],
    (k, r, n): (usize, usize, usize),
    s: f64,
) -> Vec<T> {
    let mut folded = w.to_vec();
    gemm_into(
        &mut folded,
        Operand::of(a),
        Operand::of(bm),
        (k, r, n),
        s,
        true,
    );
    folded
}

impl Kernel<3> for LoraAdapterOp {
    const NAME: &'static str = "gra-lora-adapter";

    fn forward<T: Real>(
        &self,
        [x, a, bm]: [&[T]; 3],
        [x_layout, a_layout, b_layout]: [&Layout; 3],
    ) -> Result<(Vec<T>, Shape)> {
        let k = last_dim(x_layout);
        let rows = x_layout.shape().elem_count() / k.max(1);
        let (k2, r) = a_layout.shape().dims2()?;
        let (r2, n) = b_layout.shape().dims2()?;
        if k2 != k || r2 != r || self.weight.dims() != [k, n] || self.bias.elem_count() != n {
            candle_core::bail!(
                "lora linear: shapes x {:?} W {:?} A {:?} B {:?}",
                x_layout.dims(),
                self.weight.dims(),
                a_layout.dims(),
                b_layout.dims()
            );
        }
        let (folded, out) = with_host::<T, _, 2>([&self.weight, &self.bias], |[w, b]| {
            let folded = fold_adapter(w, a, bm, (k, r, n), self.scale);
            let out = gemm_rows(x, &folded, b, rows, k, n);
            Ok((folded, out))
        })?;
        *self.folded.lock().expect("fused op lock") = Some(T::to_cpu_storage_owned(folded));
        Ok((out, Shape::from(with_last_dim(x_layout.dims(), n))))
    }

    fn gradients<T: Real>(
        &self,
        [x, a, bm]: [&Tensor; 3],
        [x_values, a_values, b_values]: [&[T]; 3],
        g: &[T],
    ) -> Result<[Option<Tensor>; 3]> {
        let (k, r) = a.dims2()?;
        let n = bm.dim(1)?;
        let rows = x.elem_count() / k.max(1);
        let s = self.scale;
        let folded = self.folded.lock().expect("fused op lock");
        let Some(folded) = folded.as_ref() else {
            candle_core::bail!("lora linear: backward before forward");
        };
        let dx = x
            .track_op()
            .then(|| {
                let folded = T::cpu_storage_as_slice(folded)?;
                tensor(
                    product(
                        Operand::of(g),
                        Operand::transposed(folded),
                        (rows, n, k),
                        1.0,
                    ),
                    x.dims(),
                )
            })
            .transpose()?;
        let da = a
            .track_op()
            .then(|| {
                let h = product(
                    Operand::of(g),
                    Operand::transposed(b_values),
                    (rows, n, r),
                    1.0,
                );
                tensor(
                    product(
                        Operand::transposed(x_values),
                        Operand::of(&h),
                        (k, rows, r),
                        s,
                    ),
                    a.dims(),
                )
            })
            .transpose()?;
        let db = bm
            .track_op()
            .then(|| {
                let xa = product(
                    Operand::of(x_values),
                    Operand::of(a_values),
                    (rows, k, r),
                    1.0,
                );
                tensor(
                    product(Operand::transposed(&xa), Operand::of(g), (r, rows, n), s),
                    bm.dims(),
                )
            })
            .transpose()?;
        Ok([dx, da, db])
    }
}

/// The trained-base op over `(x, [W; b], [vec A; vec B])`.
struct LoraLinearOp {
    rank: usize,
    scale: f64,
}

/// x W + b + s (x A) B for x `(rows, k)` from `[W; b]` and `[vec A; vec B]`, rank `r`.
fn lora_rows<T: Real>(
    x: &[T],
    wb: &[T],
    ab: &[T],
    rows: usize,
    (k, n, r): (usize, usize, usize),
    s: f64,
) -> Vec<T> {
    let (w, b) = wb.split_at(k * n);
    let (a, bm) = ab.split_at(k * r);
    let mut out = gemm_rows(x, w, b, rows, k, n);
    let xa = product(Operand::of(x), Operand::of(a), (rows, k, r), 1.0);
    gemm_into(
        &mut out,
        Operand::of(&xa),
        Operand::of(bm),
        (rows, r, n),
        s,
        true,
    );
    out
}

impl Kernel<3> for LoraLinearOp {
    const NAME: &'static str = "gra-lora-linear";

    fn forward<T: Real>(
        &self,
        [x, wb, ab]: [&[T]; 3],
        [x_layout, wb_layout, ab_layout]: [&Layout; 3],
    ) -> Result<(Vec<T>, Shape)> {
        let (rows, k) = x_layout.shape().dims2()?;
        let (k1, n) = wb_layout.shape().dims2()?;
        let r = self.rank;
        if k1 != k + 1 || ab_layout.shape().elem_count() != k * r + r * n {
            candle_core::bail!(
                "lora linear: shapes {:?} {:?} {:?}",
                x_layout.dims(),
                wb_layout.dims(),
                ab_layout.dims()
            );
        }
        let out = lora_rows(x, wb, ab, rows, (k, n, r), self.scale);
        Ok((out, Shape::from((rows, n))))
    }

    fn backward(
        &self,
        [x, wb, ab]: [&Tensor; 3],
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<[Option<Tensor>; 3]> {
        let (k, r) = (x.dim(1)?, self.rank);
        let n = grad.dim(1)?;
        let (x_d, wb_d, ab_d) = (x.detach(), wb.detach(), ab.detach());
        let w = wb_d.narrow(0, 0, k)?;
        let a = ab_d.narrow(0, 0, k * r)?.reshape((k, r))?;
        let bm = ab_d.narrow(0, k * r, r * n)?.reshape((r, n))?;
        let h = grad.matmul(&bm.t()?)?;
        let dx = x
            .track_op()
            .then(|| grad.matmul(&w.t()?)? + (h.matmul(&a.t()?)? * self.scale)?)
            .transpose()?;
        let dwb = wb
            .track_op()
            .then(|| Tensor::cat(&[&x_d.t()?.matmul(grad)?, &grad.sum_keepdim(0)?], 0))
            .transpose()?;
        let dab = ab
            .track_op()
            .then(|| {
                let da = (x_d.t()?.matmul(&h)? * self.scale)?;
                let db = (x_d.matmul(&a)?.t()?.matmul(grad)? * self.scale)?;
                Tensor::cat(&[&da.flatten_all()?, &db.flatten_all()?], 0)
            })
            .transpose()?;
        Ok([dx, dwb, dab])
    }
}

/// x W + b + scale · (x A) B for `x` of any rank (the last dimension is `in`), differentiable
/// in x, W, b, A and B.
pub fn lora_linear(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    a: &Tensor,
    bm: &Tensor,
    scale: f64,
) -> Result<Tensor> {
    if !w.track_op() && !b.track_op() {
        let op = LoraAdapterOp {
            weight: w.detach(),
            bias: b.detach(),
            scale,
            folded: std::sync::Mutex::new(None),
        };
        return x
            .contiguous()?
            .apply_op3(&a.contiguous()?, &bm.contiguous()?, Op(op));
    }
    let rank = a.dim(1)?;
    let (k, n) = w.dims2()?;
    let dims = x.dims().to_vec();
    let rows = x.elem_count() / k.max(1);
    let wb = Tensor::cat(&[w, &b.unsqueeze(0)?], 0)?;
    let ab = Tensor::cat(&[&a.flatten_all()?, &bm.flatten_all()?], 0)?;
    x.reshape((rows, k))?
        .contiguous()?
        .apply_op3(&wb, &ab, Op(LoraLinearOp { rank, scale }))?
        .reshape(with_last_dim(&dims, n))
}
