//! Layer norm over the last dimension: the plain normalisation (a test reference, and the part
//! the affine op builds on) and the affine layer norm γ ⊙ n(x) + β with its backward pass.

use super::*;

// ---------------------------------------------------------------------------------------------
// Layer normalisation without affine over the last dimension (Ba et al. 2016):
// μ = mean x, σ² = mean (x − μ)², r = 1/√(σ² + ε), y = (x − μ) r;
// backward dx = r (g − mean g − y · mean(g y)).

#[derive(Clone, Copy)]
struct LayerNorm {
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

impl RowOp for LayerNorm {
    const NAME: &'static str = "gra-layer-norm";
    const BACKWARD_NAME: &'static str = "gra-layer-norm-backward";

    fn rows<T: Real>(&self, x: &[T], width: usize) -> Vec<T> {
        layer_norm_rows(x, width, self.eps)
    }

    fn backward_rows<T: Real>(&self, x: &[T], g: &[T], width: usize) -> Vec<T> {
        layer_norm_backward_rows(x, g, width, self.eps)
    }
}

/// Layer normalisation without affine over the last dimension, differentiable.
#[cfg(test)]
pub fn layer_norm_last_dim(x: &Tensor, eps: f64) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Op(Rows(LayerNorm { eps })))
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

impl Kernel<3> for AffineLayerNorm {
    const NAME: &'static str = "gra-affine-layer-norm";

    fn forward<T: Real>(
        &self,
        [x, gamma, beta]: [&[T]; 3],
        [x_layout, gamma_layout, beta_layout]: [&Layout; 3],
    ) -> Result<(Vec<T>, Shape)> {
        let width = last_dim(x_layout);
        if gamma_layout.shape().elem_count() != width || beta_layout.shape().elem_count() != width {
            candle_core::bail!("layer norm: γ/β do not match the last dimension");
        }
        Ok((
            affine_rows(x, gamma, beta, self.eps),
            x_layout.shape().clone(),
        ))
    }

    fn backward(
        &self,
        [x, gamma, beta]: [&Tensor; 3],
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<[Option<Tensor>; 3]> {
        let x_d = x.detach().contiguous()?;
        let grad = grad.contiguous()?;
        let rows = x_d.elem_count() / last_dim(x_d.layout()).max(1);
        let dx = x
            .track_op()
            .then(|| {
                x_d.apply_op3_no_bwd(
                    &gamma.detach().contiguous()?,
                    &grad,
                    &Op(AffineLayerNormBackward { eps: self.eps }),
                )
            })
            .transpose()?;
        let width = last_dim(x_d.layout());
        let dgamma = gamma
            .track_op()
            .then(|| {
                let normalised = x_d.apply_op1_no_bwd(&Op(Rows(LayerNorm { eps: self.eps })))?;
                (normalised * &grad)?.reshape((rows, width))?.sum(0)
            })
            .transpose()?;
        let dbeta = beta
            .track_op()
            .then(|| grad.reshape((rows, width))?.sum(0))
            .transpose()?;
        Ok([dx, dgamma, dbeta])
    }
}

impl Kernel<3> for AffineLayerNormBackward {
    const NAME: &'static str = "gra-affine-layer-norm-backward";

    /// dx = r (h − mean h − n · mean(h n)) with h = g ⊙ γ: the plain backward pass of h.
    fn forward<T: Real>(
        &self,
        [x, gamma, g]: [&[T]; 3],
        [x_layout, _, _]: [&Layout; 3],
    ) -> Result<(Vec<T>, Shape)> {
        let scaled: Vec<T> = g
            .chunks_exact(gamma.len())
            .flat_map(|row| row.iter().zip(gamma).map(|(&a, &b)| a * b))
            .collect();
        let out = layer_norm_backward_rows(x, &scaled, gamma.len(), self.eps);
        Ok((out, x_layout.shape().clone()))
    }
}

/// γ ⊙ LayerNorm(x) + β over the last dimension, differentiable in all three.
pub fn affine_layer_norm(x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f64) -> Result<Tensor> {
    x.contiguous()?.apply_op3(
        &gamma.contiguous()?,
        &beta.contiguous()?,
        Op(AffineLayerNorm { eps }),
    )
}
