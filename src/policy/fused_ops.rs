//! Fused CPU kernels with hand-written backward passes for the operations that dominate a small
//! policy's training step: the linear layer and the LoRA linear layer (gemm on host buffers,
//! gradients only for tracked operands), multi-head attention on the fused qkv projection (scale
//! and key mask folded in), the affine layer norm, and the exact (erf) GELU. Plain softmax,
//! masked softmax and layer norm serve as test references and for the γ gradient.
//!
//! Why: candle 0.11's `softmax_last_dim` has no backward pass, its layer norm is a custom op
//! without one either, and its `gelu_erf` backward expands into ~10 tensor ops, each allocating a
//! buffer. On the small tensors of the mini policy that per-op overhead dominates a training step:
//! candle's backward pass gives every node a zero-filled gradient buffer and an add per input,
//! so a reshape, a slice or a transpose costs as much as an elementwise op. These ops therefore
//! cover whole layers in one node each, like PyTorch's fused kernels. They accept f32 and f64
//! (f64 is what the finite-difference gradient checks use); inputs of any layout are made
//! contiguous first. Stateless, except that the attention and the frozen-base LoRA op keep
//! one buffer of their forward pass (the probabilities, the folded weight) for their backward.
//! Every loop and gemm runs sequentially in a fixed order: bitwise reproducible on a machine.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor, WithDType};

/// The floating-point types the kernels run on.
trait Real: Copy + candle_core::WithDType {
    fn exp(self) -> Self;
    fn sqrt(self) -> Self;
    fn erf(self) -> Self;
}

impl Real for f32 {
    /// Cephes' `expf` (S. Moshier): e^x = 2^n · e^r, n = round(x / ln 2), r = x − n ln 2 split in
    /// two constants, e^r by its degree-7 minimax polynomial; relative error ≈ 1 ulp. Branch-free
    /// (x clamped to [−87.3, 88.3], where 2^n stays a normal f32; the kernels only take e^x for x ≤ 0), so the kernels' loops vectorise, unlike calls into libm.
    fn exp(self) -> Self {
        const LOG2E: f32 = std::f32::consts::LOG2_E;
        const LN2_HI: f32 = 0.693_359_4;
        const LN2_LO: f32 = -2.121_944_4e-4;
        let x = self.clamp(-87.3, 88.3);
        // Round to nearest by adding and removing 1.5·2²³ (f32 has no fraction bits left there):
        // branch-free, unlike a call to roundf.
        const ROUND: f32 = 12_582_912.0;
        let shifted = x * LOG2E + ROUND;
        let n = shifted - ROUND;
        let r = x - n * LN2_HI - n * LN2_LO;
        let z = r * r;
        let p = ((((1.987_569_1e-4 * r + 1.398_2e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
            + 1.666_666_5e-1)
            * r
            + 0.5; // Cephes: 5.0000001201e-1, which rounds to 0.5 in f32
        let y = p * z + r + 1.0;
        // 2^n from the bits: `shifted` lies in [2²³, 2²⁴), where the ulp is 1, so its bits are
        // ROUND's plus n. Integer ops only (no saturating float-to-int cast), so the loops
        // around this vectorise.
        let n_bits = shifted.to_bits().wrapping_sub(ROUND.to_bits());
        y * f32::from_bits(n_bits.wrapping_add(127) << 23)
    }
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    /// Abramowitz & Stegun 7.1.26 (|error| ≤ 1.5e-7; ≤ 5e-7 when evaluated in f32):
    /// erf x = 1 − (a₁t + a₂t² + a₃t³ + a₄t⁴ + a₅t⁵) e^(−x²), t = 1/(1 + p x), x ≥ 0, odd in x.
    /// Several times cheaper than the libm erff the GELU spent most of its time in.
    fn erf(self) -> Self {
        const P: f32 = 0.327_591_1;
        const A: [f32; 5] = [
            0.254_829_6,
            -0.284_496_74,
            1.421_413_7,
            -1.453_152,
            1.061_405_4,
        ];
        let x = self.abs();
        let t = 1.0 / (1.0 + P * x);
        let poly = t * (A[0] + t * (A[1] + t * (A[2] + t * (A[3] + t * A[4]))));
        // Our exp, not the inherent `f32::exp` (a libm call that keeps the loops scalar).
        let y = 1.0 - poly * Real::exp(-x * x);
        y.copysign(self)
    }
}

impl Real for f64 {
    fn exp(self) -> Self {
        f64::exp(self)
    }
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    fn erf(self) -> Self {
        candle_core::cpu::erf::erf_f64(self)
    }
}

/// The contiguous slice behind a storage and layout (callers pass contiguous tensors).
/// Runs `$body` (which produces a `Vec<T>`) with `T` the float type of `$storage` and wraps the
/// result as storage; other dtypes are an error naming `$what`.
macro_rules! float_storage {
    ($storage:expr, $what:literal, $t:ident => $body:expr) => {
        match $storage {
            CpuStorage::F32(_) => {
                type $t = f32;
                <$t as WithDType>::to_cpu_storage_owned($body)
            }
            CpuStorage::F64(_) => {
                type $t = f64;
                <$t as WithDType>::to_cpu_storage_owned($body)
            }
            _ => candle_core::bail!(concat!($what, ": only f32 and f64 are supported")),
        }
    };
}

fn slice<'a, T: Real>(storage: &'a CpuStorage, layout: &Layout) -> Result<&'a [T]> {
    let data = T::cpu_storage_as_slice(storage)?;
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => candle_core::bail!("fused op: input must be contiguous"),
    }
}

fn last_dim(layout: &Layout) -> usize {
    *layout.dims().last().unwrap_or(&1)
}

// ---------------------------------------------------------------------------------------------
// Softmax over the last dimension: y_i = exp(x_i − max x) / Σ_j exp(x_j − max x);
// backward dx_i = y_i (g_i − Σ_j g_j y_j).

#[cfg(test)]
struct Softmax;
#[cfg(test)]
struct SoftmaxBackward;

#[cfg(test)]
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

#[cfg(test)]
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

#[cfg(test)]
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

#[cfg(test)]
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
#[cfg(test)]
pub fn softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Softmax)
}

// ---------------------------------------------------------------------------------------------
// Attention softmax with the score scale and the key mask folded in:
// y = softmax(c · s + m) over the last dimension, s `(B, H, S, S)`, m `(B, 1, 1, S)` additive;
// backward ds = c · y (g − Σ g y). The mask takes no gradient. Saves the scale and broadcast-add
// ops and, above all, candle's reduction of the mask's (unused) broadcast gradient.

#[cfg(test)]
struct MaskedSoftmax {
    scale: f64,
}
#[cfg(test)]
struct MaskedSoftmaxBackward {
    scale: f64,
}

#[cfg(test)]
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

#[cfg(test)]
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

#[cfg(test)]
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
#[cfg(test)]
pub fn masked_softmax(scores: &Tensor, mask: &Tensor, scale: f64) -> Result<Tensor> {
    scores
        .contiguous()?
        .apply_op2(&mask.detach().contiguous()?, MaskedSoftmax { scale })
}

// ---------------------------------------------------------------------------------------------
// Layer normalisation without affine over the last dimension (Ba et al. 2016):
// μ = mean x, σ² = mean (x − μ)², r = 1/√(σ² + ε), y = (x − μ) r;
// backward dx = r (g − mean g − y · mean(g y)).

struct LayerNorm {
    eps: f64,
}
struct LayerNormBackward {
    eps: f64,
}

fn normalise_row<T: Real>(row: &[T], out: &mut [T], eps: f64) -> T {
    let n = T::from_f64(row.len() as f64);
    let mut mean = T::from_f64(0.0);
    for &v in row {
        mean += v;
    }
    mean /= n;
    let mut var = T::from_f64(0.0);
    for &v in row {
        var += (v - mean) * (v - mean);
    }
    var /= n;
    let rstd = T::from_f64(1.0) / (var + T::from_f64(eps)).sqrt();
    for (o, &v) in out.iter_mut().zip(row) {
        *o = (v - mean) * rstd;
    }
    rstd
}

fn layer_norm_rows<T: Real>(x: &[T], n: usize, eps: f64) -> Vec<T> {
    let mut out = vec![T::from_f64(0.0); x.len()];
    for (row, out_row) in x.chunks_exact(n).zip(out.chunks_exact_mut(n)) {
        normalise_row(row, out_row, eps);
    }
    out
}

fn layer_norm_backward_rows<T: Real>(x: &[T], g: &[T], n: usize, eps: f64) -> Vec<T> {
    let mut out = vec![T::from_f64(0.0); x.len()];
    let mut y = vec![T::from_f64(0.0); n];
    let count = T::from_f64(n as f64);
    for ((row, g_row), out_row) in x
        .chunks_exact(n)
        .zip(g.chunks_exact(n))
        .zip(out.chunks_exact_mut(n))
    {
        let rstd = normalise_row(row, &mut y, eps);
        let mut mean_g = T::from_f64(0.0);
        let mut mean_gy = T::from_f64(0.0);
        for (&gi, &yi) in g_row.iter().zip(&y) {
            mean_g += gi;
            mean_gy += gi * yi;
        }
        mean_g /= count;
        mean_gy /= count;
        for ((o, &gi), &yi) in out_row.iter_mut().zip(g_row).zip(&y) {
            *o = rstd * (gi - mean_g - yi * mean_gy);
        }
    }
    out
}

impl CustomOp1 for LayerNorm {
    fn name(&self) -> &'static str {
        "gra-layer-norm"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let n = last_dim(layout);
        let out = float_storage!(storage, "layer norm", T => layer_norm_rows(
            slice::<T>(storage, layout)?,
            n,
            self.eps
        ));
        Ok((out, layout.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let grad = arg.contiguous()?.apply_op2_no_bwd(
            &grad_res.contiguous()?,
            &LayerNormBackward { eps: self.eps },
        )?;
        Ok(Some(grad))
    }
}

impl CustomOp2 for LayerNormBackward {
    fn name(&self) -> &'static str {
        "gra-layer-norm-backward"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let n = last_dim(l1);
        let out = float_storage!(s1, "layer norm backward", T => layer_norm_backward_rows(
            slice::<T>(s1, l1)?,
            slice::<T>(s2, l2)?,
            n,
            self.eps,
        ));
        Ok((out, l1.shape().clone()))
    }
}

/// Layer normalisation without affine over the last dimension, differentiable.
#[cfg(test)]
pub fn layer_norm_last_dim(x: &Tensor, eps: f64) -> Result<Tensor> {
    x.contiguous()?.apply_op1(LayerNorm { eps })
}

// ---------------------------------------------------------------------------------------------
// Exact GELU (Hendrycks & Gimpel 2016): y = x Φ(x), Φ(x) = ½(1 + erf(x/√2));
// backward dy/dx = Φ(x) + x φ(x), φ(x) = exp(−x²/2)/√(2π).

struct Gelu;
struct GeluBackward;

const FRAC_1_SQRT_2: f64 = std::f64::consts::FRAC_1_SQRT_2;
/// 1/√(2π).
const FRAC_1_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

fn gelu_values<T: Real>(x: &[T]) -> Vec<T> {
    let half = T::from_f64(0.5);
    let one = T::from_f64(1.0);
    let k = T::from_f64(FRAC_1_SQRT_2);
    x.iter()
        .map(|&v| v * half * (one + (v * k).erf()))
        .collect()
}

fn gelu_backward_values<T: Real>(x: &[T], g: &[T]) -> Vec<T> {
    let half = T::from_f64(0.5);
    let one = T::from_f64(1.0);
    let k = T::from_f64(FRAC_1_SQRT_2);
    let c = T::from_f64(FRAC_1_SQRT_2PI);
    x.iter()
        .zip(g)
        .map(|(&v, &gi)| {
            let cdf = half * (one + (v * k).erf());
            let pdf = c * (T::from_f64(-0.5) * v * v).exp();
            gi * (cdf + v * pdf)
        })
        .collect()
}

impl CustomOp1 for Gelu {
    fn name(&self) -> &'static str {
        "gra-gelu"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let out = float_storage!(storage, "gelu", T => gelu_values(slice::<T>(storage, layout)?));
        Ok((out, layout.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let grad = arg
            .contiguous()?
            .apply_op2_no_bwd(&grad_res.contiguous()?, &GeluBackward)?;
        Ok(Some(grad))
    }
}

impl CustomOp2 for GeluBackward {
    fn name(&self) -> &'static str {
        "gra-gelu-backward"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let out = float_storage!(s1, "gelu backward", T => gelu_backward_values(
            slice::<T>(s1, l1)?,
            slice::<T>(s2, l2)?,
        ));
        Ok((out, l1.shape().clone()))
    }
}

/// Exact GELU, differentiable.
pub fn gelu(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Gelu)
}

// ---------------------------------------------------------------------------------------------
// Shared plumbing of the gemm-based ops: strided gemm on host slices (a transposed operand is a
// stride swap, never a copy), reading a tensor's host slice, and building a tensor from a Vec.

/// dst `(m, n)` = (dst if `accumulate`) + alpha · op(lhs) · op(rhs), all row-major; op(X) is X,
/// or Xᵀ of the row-major matrix stored in X when the flag is set (lhs `(m, k)` or `(k, m)`,
/// rhs `(k, n)` or `(n, k)`).
#[allow(clippy::too_many_arguments)]
fn gemm_into<T: Real>(
    dst: &mut [T],
    lhs: &[T],
    lhs_transposed: bool,
    rhs: &[T],
    rhs_transposed: bool,
    (m, k, n): (usize, usize, usize),
    alpha: f64,
    accumulate: bool,
) {
    assert!(dst.len() == m * n && lhs.len() == m * k && rhs.len() == k * n);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst.fill(T::from_f64(0.0));
        }
        return;
    }
    // (column stride, row stride) of op(X) over X's row-major storage.
    let (lhs_cs, lhs_rs) = if lhs_transposed { (m, 1) } else { (1, k) };
    let (rhs_cs, rhs_rs) = if rhs_transposed { (k, 1) } else { (1, n) };
    // SAFETY: the lengths are asserted above, so every index gemm forms from these sizes and
    // strides is in bounds; `dst` is a unique borrow, so it overlaps neither operand.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            T::from_f64(1.0),
            T::from_f64(alpha),
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// `rows` copies of `bias`, the initial destination of a gemm that adds it.
fn repeat_rows<T: Real>(bias: &[T], rows: usize) -> Vec<T> {
    let mut out = Vec::with_capacity(rows * bias.len());
    for _ in 0..rows {
        out.extend_from_slice(bias);
    }
    out
}

/// Σ over the rows of the `(rows, n)` matrix `g`, row by row in order.
fn column_sums<T: Real>(g: &[T], n: usize) -> Vec<T> {
    let mut out = vec![T::from_f64(0.0); n];
    for row in g.chunks_exact(n) {
        for (o, &v) in out.iter_mut().zip(row) {
            *o += v;
        }
    }
    out
}

/// `t` made contiguous (a shared handle when it already is) and its layout; read its values
/// with `storage_and_layout` and [`host`].
fn storage_of(t: &Tensor) -> Result<(Tensor, candle_core::Layout)> {
    let t = t.contiguous()?;
    let layout = t.layout().clone();
    Ok((t, layout))
}

/// The host slice of a tensor made contiguous by [`storage_of`], under its read guard.
fn host<'a, T: Real>(guard: &'a candle_core::StorageRef<'_>, layout: &Layout) -> Result<&'a [T]> {
    match &**guard {
        candle_core::Storage::Cpu(storage) => slice::<T>(storage, layout),
        _ => candle_core::bail!("fused op: only the CPU device is supported"),
    }
}

/// A CPU tensor of `shape` holding `values`.
fn tensor<T: Real>(values: Vec<T>, shape: &[usize]) -> Result<Tensor> {
    Tensor::from_vec(values, shape, &candle_core::Device::Cpu)
}

/// `dims` with the last dimension replaced by `last`.
fn with_last_dim(dims: &[usize], last: usize) -> Vec<usize> {
    let mut out = dims.to_vec();
    if let Some(l) = out.last_mut() {
        *l = last;
    }
    out
}

/// Runs `$body` with `$t` bound to the float type of `$dtype` (f32 or f64).
macro_rules! with_float {
    ($dtype:expr, $t:ident => $body:expr) => {
        match $dtype {
            candle_core::DType::F32 => {
                type $t = f32;
                $body
            }
            candle_core::DType::F64 => {
                type $t = f64;
                $body
            }
            other => candle_core::bail!("fused op: {other:?} is not supported (f32 or f64)"),
        }
    };
}

// ---------------------------------------------------------------------------------------------
// Linear layer y = x W + b on x `(…, in)` (any rank; rows are all but the last dimension),
// W `(in, out)`, b `(out)`, one gemm with the bias as the initial destination. Backward:
// dx = g Wᵀ; dW = xᵀ g and db = Σ_rows g, each only when that argument is tracked by autograd
// (candle's own matmul backward always computes both operands' gradients, which for frozen
// weights is wasted work), each one gemm on the host buffers. Taking any rank saves the two
// reshape nodes around a 2-D op, each of which costs a zero-filled gradient buffer and an add in
// candle's backward pass.

struct LinearOp;

fn gemm_rows<T: Real>(x: &[T], w: &[T], b: &[T], rows: usize, k: usize, n: usize) -> Vec<T> {
    let mut out = repeat_rows(b, rows);
    gemm_into(&mut out, x, false, w, false, (rows, k, n), 1.0, true);
    out
}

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

/// The float type of a storage.
fn storage_dtype(storage: &CpuStorage) -> candle_core::DType {
    match storage {
        CpuStorage::F64(_) => candle_core::DType::F64,
        CpuStorage::F32(_) => candle_core::DType::F32,
        _ => candle_core::DType::U8,
    }
}

// ---------------------------------------------------------------------------------------------
// Affine layer norm y = γ ⊙ n(x) + β (n: the normalisation above). Backward with h = g ⊙ γ:
// dx = r (h − mean h − n · mean(h n)); dγ = Σ_rows g ⊙ n, dβ = Σ_rows g (only when tracked).

struct AffineLayerNorm {
    eps: f64,
}
struct AffineLayerNormBackward {
    eps: f64,
}

fn affine_rows<T: Real>(x: &[T], gamma: &[T], beta: &[T], eps: f64) -> Vec<T> {
    let n = gamma.len();
    // Every element is written below; the zero fill only makes the buffer safe to hand out.
    let mut out = vec![T::from_f64(0.0); x.len()];
    for (row, out_row) in x.chunks_exact(n).zip(out.chunks_exact_mut(n)) {
        normalise_row(row, out_row, eps);
        for ((o, &g), &b) in out_row.iter_mut().zip(gamma).zip(beta) {
            *o = *o * g + b;
        }
    }
    out
}

impl candle_core::CustomOp3 for AffineLayerNorm {
    fn name(&self) -> &'static str {
        "gra-affine-layer-norm"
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
        if l2.shape().elem_count() != last_dim(l1) || l3.shape().elem_count() != last_dim(l1) {
            candle_core::bail!("layer norm: γ/β do not match the last dimension");
        }
        let out = float_storage!(s1, "layer norm", T => affine_rows(
            slice::<T>(s1, l1)?,
            slice::<T>(s2, l2)?,
            slice::<T>(s3, l3)?,
            self.eps,
        ));
        Ok((out, l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        beta: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let x_d = x.detach().contiguous()?;
        let grad = grad.contiguous()?;
        let rows = x_d.elem_count() / last_dim(x_d.layout()).max(1);
        let dx = x
            .track_op()
            .then(|| {
                x_d.apply_op3_no_bwd(
                    &gamma.detach().contiguous()?,
                    &grad,
                    &AffineLayerNormBackward { eps: self.eps },
                )
            })
            .transpose()?;
        let width = last_dim(x_d.layout());
        let dgamma = gamma
            .track_op()
            .then(|| {
                let normalised = x_d.apply_op1_no_bwd(&LayerNorm { eps: self.eps })?;
                (normalised * &grad)?.reshape((rows, width))?.sum(0)
            })
            .transpose()?;
        let dbeta = beta
            .track_op()
            .then(|| grad.reshape((rows, width))?.sum(0))
            .transpose()?;
        Ok((dx, dgamma, dbeta))
    }
}

impl candle_core::CustomOp3 for AffineLayerNormBackward {
    fn name(&self) -> &'static str {
        "gra-affine-layer-norm-backward"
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
        fn run<T: Real>(x: &[T], gamma: &[T], g: &[T], eps: f64) -> Vec<T> {
            let scaled: Vec<T> = g
                .chunks_exact(gamma.len())
                .flat_map(|row| row.iter().zip(gamma).map(|(&a, &b)| a * b))
                .collect();
            layer_norm_backward_rows(x, &scaled, gamma.len(), eps)
        }
        let out = float_storage!(s1, "layer norm backward", T => run(
            slice::<T>(s1, l1)?,
            slice::<T>(s2, l2)?,
            slice::<T>(s3, l3)?,
            self.eps,
        ));
        Ok((out, l1.shape().clone()))
    }
}

/// γ ⊙ LayerNorm(x) + β over the last dimension, differentiable in all three.
pub fn affine_layer_norm(x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f64) -> Result<Tensor> {
    x.contiguous()?.apply_op3(
        &gamma.contiguous()?,
        &beta.contiguous()?,
        AffineLayerNorm { eps },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    /// Central finite differences of `sum(f(x) * w)` against the backward pass, in f64.
    fn check(f: impl Fn(&Tensor) -> Result<Tensor>) {
        let device = Device::Cpu;
        let values: Vec<f64> = (0..24)
            .map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.3)
            .collect();
        let weights: Vec<f64> = (0..24).map(|i| ((i * 13 % 7) as f64 - 3.0) * 0.5).collect();
        let w = Tensor::from_vec(weights, (4, 6), &device).unwrap();
        let x = Var::from_vec(values.clone(), (4, 6), &device).unwrap();
        let loss = (f(x.as_tensor()).unwrap() * &w).unwrap().sum_all().unwrap();
        let grads = loss.backward().unwrap();
        let analytic: Vec<f64> = grads
            .get(x.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_finite_differences(&values, (4, 6), &analytic, |t| {
            (f(t).unwrap() * &w).unwrap().sum_all().unwrap()
        });
    }

    /// Asserts that `analytic` is the gradient of the scalar `loss` at `values` (shape
    /// `shape`), element by element, by central differences.
    fn assert_finite_differences(
        values: &[f64],
        shape: impl candle_core::shape::ShapeWithOneHole + Copy,
        analytic: &[f64],
        loss: impl Fn(&Tensor) -> Tensor,
    ) {
        let h = 1e-6;
        for i in 0..values.len() {
            let eval = |delta: f64| {
                let mut v = values.to_vec();
                v[i] += delta;
                let t = Tensor::from_vec(v, shape, &Device::Cpu).unwrap();
                loss(&t).to_scalar::<f64>().unwrap()
            };
            let numeric = (eval(h) - eval(-h)) / (2.0 * h);
            assert!(
                (numeric - analytic[i]).abs() < 1e-6 * (1.0 + numeric.abs()),
                "element {i}: numeric {numeric} vs analytic {}",
                analytic[i]
            );
        }
    }

    #[test]
    fn softmax_gradient_matches_finite_differences() {
        check(softmax_last_dim);
    }

    #[test]
    fn layer_norm_gradient_matches_finite_differences() {
        check(|x| layer_norm_last_dim(x, 1e-5));
    }

    #[test]
    fn gelu_gradient_matches_finite_differences() {
        check(gelu);
    }

    #[test]
    fn linear_gradients_match_finite_differences() {
        let device = Device::Cpu;
        let values = |n: usize, k: f64| (0..n).map(move |i| (i as f64 * k).sin());
        let w = Tensor::from_iter(values(36, 0.7), &device)
            .unwrap()
            .reshape((6, 6))
            .unwrap();
        let b = Tensor::from_iter(values(6, 1.3), &device).unwrap();
        // Gradient with respect to x.
        check(|x| linear(x, &w, &b));
        // Gradient with respect to W (the checked variable is the (4, 6) weight).
        let x = Tensor::from_iter(values(16, 0.37), &device)
            .unwrap()
            .reshape((4, 4))
            .unwrap();
        check(|weight| linear(&x, weight, &b));
        // Gradient with respect to b, broadcast over rows by a 4×6 weight of the bias.
        let w4 = Tensor::from_iter(values(24, 0.9), &device)
            .unwrap()
            .reshape((4, 6))
            .unwrap();
        check(|bias| {
            let row = bias.sum(0)?;
            linear(&x, &w4, &row)
        });
    }

    #[test]
    fn masked_softmax_matches_softmax_and_its_gradient() {
        let device = Device::Cpu;
        // Scores (1, 4, 6, 6) seen by `check` as (4, 6) rows: reshape inside the closure.
        let mask = Tensor::new(&[[[[0.0f64, 0.0, -1e9, 0.0, 0.0, -1e9]]]], &device).unwrap();
        let f = |x: &Tensor| -> Result<Tensor> {
            let scores = x.reshape((1, 1, 4, 6))?;
            let padded = Tensor::cat(&[&scores, &scores.zeros_like()?.narrow(2, 0, 2)?], 2)?;
            masked_softmax(&padded, &mask, 0.7)?
                .narrow(2, 0, 4)?
                .reshape((4, 6))
        };
        check(f);
        let x = Tensor::from_iter((0..36).map(|i| (i as f64 * 0.3).cos()), &device)
            .unwrap()
            .reshape((1, 1, 6, 6))
            .unwrap();
        let ours: Vec<f64> = masked_softmax(&x, &mask, 0.7)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let reference: Vec<f64> =
            softmax_last_dim(&(x * 0.7).unwrap().broadcast_add(&mask).unwrap())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
        for (a, b) in ours.iter().zip(&reference) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!(ours[2].abs() < 1e-300 && ours[5].abs() < 1e-300);
    }

    #[test]
    fn lora_linear_matches_unfused_ops_and_finite_differences() {
        let device = Device::Cpu;
        let values = |n: usize, k: f64| (0..n).map(move |i| (i as f64 * k).sin());
        let w = Tensor::from_iter(values(36, 0.7), &device)
            .unwrap()
            .reshape((6, 6))
            .unwrap();
        let b = Tensor::from_iter(values(6, 1.3), &device).unwrap();
        let a = Tensor::from_iter(values(12, 0.5), &device)
            .unwrap()
            .reshape((6, 2))
            .unwrap();
        let bm = Tensor::from_iter(values(12, 0.9), &device)
            .unwrap()
            .reshape((2, 6))
            .unwrap();
        let x = Tensor::from_iter(values(24, 0.37), &device)
            .unwrap()
            .reshape((4, 6))
            .unwrap();
        let ours: Vec<f64> = lora_linear(&x, &w, &b, &a, &bm, 1.5)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let reference = (x.matmul(&w).unwrap().broadcast_add(&b).unwrap()
            + (x.matmul(&a).unwrap().matmul(&bm).unwrap() * 1.5).unwrap())
        .unwrap();
        let reference: Vec<f64> = reference.flatten_all().unwrap().to_vec1().unwrap();
        for (o, r) in ours.iter().zip(&reference) {
            assert!((o - r).abs() < 1e-12);
        }
        check(|x| lora_linear(x, &w, &b, &a, &bm, 1.5));
        // A as the checked variable: (4, 6) rows are A's transpose for a 4-wide input.
        let x4 = Tensor::from_iter(values(16, 0.21), &device)
            .unwrap()
            .reshape((4, 4))
            .unwrap();
        let w4 = Tensor::from_iter(values(24, 0.3), &device)
            .unwrap()
            .reshape((4, 6))
            .unwrap();
        let b6 = Tensor::from_iter(values(6, 0.8), &device).unwrap();
        let bm66 = Tensor::from_iter(values(36, 0.6), &device)
            .unwrap()
            .reshape((6, 6))
            .unwrap();
        check(|at| lora_linear(&x4, &w4, &b6, &at.t()?.contiguous()?.t()?, &bm66, 0.5));
        check(|wt| lora_linear(&x4, wt, &b6, &w4, &bm66, 0.5));
        let a46 = w4.clone();
        check(|bt| {
            let bt6 = Tensor::cat(&[bt, &bt.narrow(0, 0, 2)?], 0)?;
            lora_linear(&x4, &w4, &b6, &a46, &bt6, 0.5)
        });
    }

    #[test]
    fn affine_layer_norm_gradients_match_finite_differences() {
        let device = Device::Cpu;
        let gamma = Tensor::new(&[1.5f64, -0.5, 0.7, 1.0, 2.0, 0.3], &device).unwrap();
        let beta = Tensor::new(&[0.1f64, 0.0, -0.3, 0.2, 0.0, 0.5], &device).unwrap();
        check(|x| affine_layer_norm(x, &gamma, &beta, 1e-5));
    }

    #[test]
    fn linear_and_affine_norm_match_unfused_candle_ops() {
        let device = Device::Cpu;
        let x = Tensor::from_iter((0..40).map(|i| (i as f64 * 0.61).sin()), &device)
            .unwrap()
            .reshape((5, 8))
            .unwrap();
        let w = Tensor::from_iter((0..24).map(|i| (i as f64 * 0.23).cos()), &device)
            .unwrap()
            .reshape((8, 3))
            .unwrap();
        let b = Tensor::new(&[0.5f64, -1.0, 2.0], &device).unwrap();
        let ours: Vec<f64> = linear(&x, &w, &b)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let reference: Vec<f64> = x
            .matmul(&w)
            .unwrap()
            .broadcast_add(&b)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        for (a, r) in ours.iter().zip(&reference) {
            assert!((a - r).abs() < 1e-12, "{ours:?} vs {reference:?}");
        }
        let gamma = Tensor::from_iter((0..8).map(|i| 0.5 + i as f64 * 0.1), &device).unwrap();
        let beta = Tensor::from_iter((0..8).map(|i| i as f64 * -0.2), &device).unwrap();
        let ours: Vec<f64> = affine_layer_norm(&x, &gamma, &beta, 1e-5)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let reference: Vec<f64> = candle_nn::ops::layer_norm_slow(&x, &gamma, &beta, 1e-5)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        for (a, r) in ours.iter().zip(&reference) {
            assert!((a - r).abs() < 1e-9, "{ours:?} vs {reference:?}");
        }
    }

    /// The unfused attention the fused op replaced: reshape, permute, q kᵀ, masked softmax, · v.
    fn reference_attention(qkv: &Tensor, mask: &Tensor, heads: usize) -> Result<Tensor> {
        let (batch, sequence, three_width) = qkv.dims3()?;
        let width = three_width / 3;
        let head_dim = width / heads;
        let qkv = qkv
            .reshape((batch, sequence, 3, heads, head_dim))?
            .permute((2, 0, 3, 1, 4))?
            .contiguous()?;
        let (q, k, v) = (qkv.get(0)?, qkv.get(1)?, qkv.get(2)?);
        let scores = q.matmul(&k.t()?)?;
        let weights = masked_softmax(&scores, mask, 1.0 / (head_dim as f64).sqrt())?;
        weights
            .matmul(&v)?
            .transpose(1, 2)?
            .reshape((batch, sequence, width))
    }

    #[test]
    fn attention_matches_unfused_ops_and_finite_differences() {
        let device = Device::Cpu;
        let (batch, sequence, heads, width) = (2, 3, 2, 4);
        let values: Vec<f64> = (0..batch * sequence * 3 * width)
            .map(|i| (i as f64 * 0.37).sin())
            .collect();
        let shape = (batch, sequence, 3 * width);
        let mask = Tensor::new(&[[[[0.0f64, -1e9, 0.0]]], [[[0.0, 0.0, 0.0]]]], &device).unwrap();
        let weights = Tensor::from_iter(
            (0..batch * sequence * width).map(|i| ((i * 7 % 5) as f64 - 2.0) * 0.5),
            &device,
        )
        .unwrap()
        .reshape((batch, sequence, width))
        .unwrap();
        let qkv = Var::from_vec(values.clone(), shape, &device).unwrap();
        let fused = attention(qkv.as_tensor(), &mask, heads, 1.0 / 2f64.sqrt()).unwrap();
        let reference = reference_attention(qkv.as_tensor(), &mask, heads).unwrap();
        let (f, r): (Vec<f64>, Vec<f64>) = (
            fused.flatten_all().unwrap().to_vec1().unwrap(),
            reference.flatten_all().unwrap().to_vec1().unwrap(),
        );
        for (a, b) in f.iter().zip(&r) {
            assert!((a - b).abs() < 1e-12, "{f:?} vs {r:?}");
        }
        let loss = |t: &Tensor| {
            (attention(t, &mask, heads, 1.0 / 2f64.sqrt()).unwrap() * &weights)
                .unwrap()
                .sum_all()
                .unwrap()
        };
        let grads = loss(qkv.as_tensor()).backward().unwrap();
        let analytic: Vec<f64> = grads
            .get(qkv.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let reference_grads = (reference * &weights)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let reference_grad: Vec<f64> = reference_grads
            .get(qkv.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_finite_differences(&values, shape, &analytic, loss);
        for (reference, ours) in reference_grad.iter().zip(&analytic) {
            assert!((reference - ours).abs() < 1e-10);
        }
    }

    #[test]
    fn fast_f32_exp_is_within_two_ulp() {
        for i in -8700..=8800 {
            let x = i as f32 / 100.0;
            let ours = Real::exp(x);
            let reference = f64::from(x).exp();
            let relative = (f64::from(ours) - reference).abs() / reference;
            assert!(relative < 2.5e-7, "exp({x}): {ours} vs {reference}");
        }
        assert!(Real::exp(-1e9f32) < 1e-37);
    }

    #[test]
    fn fast_f32_erf_is_within_its_bound() {
        for i in -4000..=4000 {
            let x = i as f64 / 1000.0;
            let ours = f64::from(Real::erf(x as f32));
            let reference = candle_core::cpu::erf::erf_f64(f64::from(x as f32));
            assert!(
                (ours - reference).abs() < 5e-7,
                "erf({x}): {ours} vs {reference}"
            );
        }
    }

    #[test]
    fn forward_values_match_reference_formulas() {
        let device = Device::Cpu;
        let x = Tensor::new(&[[1.0f64, 2.0, 3.0]], &device).unwrap();
        let s: Vec<f64> = softmax_last_dim(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let z: f64 = [1.0f64, 2.0, 3.0].iter().map(|v| v.exp()).sum();
        for (i, v) in [1.0f64, 2.0, 3.0].iter().enumerate() {
            assert!((s[i] - v.exp() / z).abs() < 1e-12);
        }
        let n: Vec<f64> = layer_norm_last_dim(&x, 0.0)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let sd = (2.0f64 / 3.0).sqrt();
        assert!((n[0] + 1.0 / sd).abs() < 1e-9 && n[1].abs() < 1e-12);
        // GELU(1) = Φ(1) = 0.841344746…
        let g: Vec<f64> = gelu(&x).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        assert!((g[0] - 0.841_344_746_068_542_9).abs() < 1e-7);
    }
}
