//! The exact (erf) GELU and its backward pass.

use super::*;

// ---------------------------------------------------------------------------------------------
// Exact GELU (Hendrycks & Gimpel 2016): y = x Φ(x), Φ(x) = ½(1 + erf(x/√2));
// backward dy/dx = Φ(x) + x φ(x), φ(x) = exp(−x²/2)/√(2π).

#[derive(Clone, Copy)]
struct Gelu;

const FRAC_1_SQRT_2: f64 = std::f64::consts::FRAC_1_SQRT_2;
/// 1/√(2π).
const FRAC_1_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

impl RowOp for Gelu {
    const NAME: &'static str = "gra-gelu";
    const BACKWARD_NAME: &'static str = "gra-gelu-backward";

    fn rows<T: Real>(&self, x: &[T], _width: usize) -> Vec<T> {
        let half = T::from_f64(0.5);
        let one = T::from_f64(1.0);
        let k = T::from_f64(FRAC_1_SQRT_2);
        x.iter()
            .map(|&v| v * half * (one + (v * k).erf()))
            .collect()
    }

    fn backward_rows<T: Real>(&self, x: &[T], g: &[T], _width: usize) -> Vec<T> {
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
}

/// Exact GELU, differentiable.
pub fn gelu(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Op(Rows(Gelu)))
}
