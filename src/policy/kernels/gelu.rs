//! The exact (erf) GELU and its backward pass.

use super::*;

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
