//! Fused CPU kernels with hand-written backward passes, one kernel per file for the operations that dominate a small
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
//!
//! Files: `linear.rs` (the linear layer), `lora.rs` (the LoRA linear layer and its frozen-base
//! variant), `attention.rs` (multi-head attention on the fused qkv projection), `layer_norm.rs`
//! (the affine layer norm, with the plain one it builds on), `gelu.rs` (the exact GELU); this
//! file holds what they share (the float types, host slices, the strided gemm). The test-only
//! references (softmax, masked softmax) are in `reference.rs`, the gradient checks in `tests.rs`.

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

fn gemm_rows<T: Real>(x: &[T], w: &[T], b: &[T], rows: usize, k: usize, n: usize) -> Vec<T> {
    let mut out = repeat_rows(b, rows);
    gemm_into(&mut out, x, false, w, false, (rows, k, n), 1.0, true);
    out
}

/// The float type of a storage.
fn storage_dtype(storage: &CpuStorage) -> candle_core::DType {
    match storage {
        CpuStorage::F64(_) => candle_core::DType::F64,
        CpuStorage::F32(_) => candle_core::DType::F32,
        _ => candle_core::DType::U8,
    }
}

mod attention;
mod gelu;
mod layer_norm;
mod linear;
mod lora;
#[cfg(test)]
mod reference;
#[cfg(test)]
mod tests;

pub use attention::attention;
pub use gelu::gelu;
pub use layer_norm::affine_layer_norm;
pub use linear::linear;
pub use lora::lora_linear;
