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
    gemm_into(&mut folded, a, false, bm, false, (k, r, n), s, true);
    folded
}

impl candle_core::CustomOp3 for LoraAdapterOp {
    fn name(&self) -> &'static str {
        "gra-lora-adapter"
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
        let (k2, r) = l2.shape().dims2()?;
        let (r2, n) = l3.shape().dims2()?;
        if k2 != k || r2 != r || self.weight.dims() != [k, n] || self.bias.elem_count() != n {
            candle_core::bail!(
                "lora linear: shapes x {:?} W {:?} A {:?} B {:?}",
                l1.dims(),
                self.weight.dims(),
                l2.dims(),
                l3.dims()
            );
        }
        let (w_t, w_l) = storage_of(&self.weight)?;
        let (b_t, b_l) = storage_of(&self.bias)?;
        let (w_s, b_s) = (w_t.storage_and_layout().0, b_t.storage_and_layout().0);
        let (folded, out) = with_float!(storage_dtype(s1), T => {
            let folded = fold_adapter(
                host::<T>(&w_s, &w_l)?,
                slice::<T>(s2, l2)?,
                slice::<T>(s3, l3)?,
                (k, r, n),
                self.scale,
            );
            let out = gemm_rows(slice::<T>(s1, l1)?, &folded, host::<T>(&b_s, &b_l)?, rows, k, n);
            (T::to_cpu_storage_owned(folded), T::to_cpu_storage_owned(out))
        });
        *self.folded.lock().expect("fused op lock") = Some(folded);
        Ok((out, Shape::from(with_last_dim(l1.dims(), n))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        a: &Tensor,
        bm: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (k, r) = a.dims2()?;
        let n = bm.dim(1)?;
        let rows = x.elem_count() / k.max(1);
        let s = self.scale;
        let (x_t, x_l) = storage_of(&x.detach())?;
        let (a_t, a_l) = storage_of(&a.detach())?;
        let (b_t, b_l) = storage_of(&bm.detach())?;
        let (g_t, g_l) = storage_of(grad)?;
        let (x_s, a_s, b_s, g_s) = (
            x_t.storage_and_layout().0,
            a_t.storage_and_layout().0,
            b_t.storage_and_layout().0,
            g_t.storage_and_layout().0,
        );
        let folded = self.folded.lock().expect("fused op lock");
        let Some(folded) = folded.as_ref() else {
            candle_core::bail!("lora linear: backward before forward");
        };
        with_float!(x.dtype(), T => {
            let xv = host::<T>(&x_s, &x_l)?;
            let av = host::<T>(&a_s, &a_l)?;
            let bv = host::<T>(&b_s, &b_l)?;
            let gv = host::<T>(&g_s, &g_l)?;
            let dx = if x.track_op() {
                let folded = T::cpu_storage_as_slice(folded)?;
                let mut dx = vec![T::from_f64(0.0); rows * k];
                gemm_into(&mut dx, gv, false, folded, true, (rows, n, k), 1.0, false);
                Some(tensor(dx, x.dims())?)
            } else {
                None
            };
            let da = if a.track_op() {
                let mut h = vec![T::from_f64(0.0); rows * r];
                gemm_into(&mut h, gv, false, bv, true, (rows, n, r), 1.0, false);
                let mut da = vec![T::from_f64(0.0); k * r];
                gemm_into(&mut da, xv, true, &h, false, (k, rows, r), s, false);
                Some(tensor(da, a.dims())?)
            } else {
                None
            };
            let db = if bm.track_op() {
                let mut xa = vec![T::from_f64(0.0); rows * r];
                gemm_into(&mut xa, xv, false, av, false, (rows, k, r), 1.0, false);
                let mut db = vec![T::from_f64(0.0); r * n];
                gemm_into(&mut db, &xa, true, gv, false, (r, rows, n), s, false);
                Some(tensor(db, bm.dims())?)
            } else {
                None
            };
            Ok((dx, da, db))
        })
    }
}

/// The trained-base op over `(x, [W; b], [vec A; vec B])`.
struct LoraLinearOp {
    rank: usize,
    scale: f64,
}

#[allow(clippy::too_many_arguments)]
fn lora_rows<T: Real>(
    x: &[T],
    wb: &[T],
    ab: &[T],
    rows: usize,
    k: usize,
    n: usize,
    r: usize,
    s: f64,
) -> Vec<T> {
    let (w, b) = wb.split_at(k * n);
    let (a, bm) = ab.split_at(k * r);
    let mut out = repeat_rows(b, rows);
    gemm_into(&mut out, x, false, w, false, (rows, k, n), 1.0, true);
    let mut xa = vec![T::from_f64(0.0); rows * r];
    gemm_into(&mut xa, x, false, a, false, (rows, k, r), 1.0, false);
    gemm_into(&mut out, &xa, false, bm, false, (rows, r, n), s, true);
    out
}

impl candle_core::CustomOp3 for LoraLinearOp {
    fn name(&self) -> &'static str {
        "gra-lora-linear"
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
        let (rows, k) = l1.shape().dims2()?;
        let (k1, n) = l2.shape().dims2()?;
        let r = self.rank;
        if k1 != k + 1 || l3.shape().elem_count() != k * r + r * n {
            candle_core::bail!(
                "lora linear: shapes {:?} {:?} {:?}",
                l1.dims(),
                l2.dims(),
                l3.dims()
            );
        }
        let out = float_storage!(s1, "lora linear", T => lora_rows(
            slice::<T>(s1, l1)?,
            slice::<T>(s2, l2)?,
            slice::<T>(s3, l3)?,
            rows,
            k,
            n,
            r,
            self.scale,
        ));
        Ok((out, Shape::from((rows, n))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        wb: &Tensor,
        ab: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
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
        Ok((dx, dwb, dab))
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
            .apply_op3(&a.contiguous()?, &bm.contiguous()?, op);
    }
    let rank = a.dim(1)?;
    let (k, n) = w.dims2()?;
    let dims = x.dims().to_vec();
    let rows = x.elem_count() / k.max(1);
    let wb = Tensor::cat(&[w, &b.unsqueeze(0)?], 0)?;
    let ab = Tensor::cat(&[&a.flatten_all()?, &bm.flatten_all()?], 0)?;
    x.reshape((rows, k))?
        .contiguous()?
        .apply_op3(&wb, &ab, LoraLinearOp { rank, scale })?
        .reshape(with_last_dim(&dims, n))
}
