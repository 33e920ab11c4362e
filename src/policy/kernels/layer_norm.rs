//! Layer norm over the last dimension: the plain normalisation (a test reference, and the part
//! the affine op builds on) and the affine layer norm γ ⊙ n(x) + β with its backward pass.

use super::*;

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
