//! Helpers shared by the policy's integration tests.
#![allow(dead_code)]

use candle_core::{DType, Tensor};
use candle_nn::VarMap;

/// Largest |a - b| over all elements (any float dtype).
pub fn max_abs_diff(a: &Tensor, b: &Tensor) -> f64 {
    max_abs(&(a - b).unwrap())
}

/// Largest |t| over all elements (any float dtype).
pub fn max_abs(t: &Tensor) -> f64 {
    t.abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_dtype(DType::F64)
        .unwrap()
        .to_scalar::<f64>()
        .unwrap()
}

/// Checks backprop against central finite differences for three entries (first, middle, last) of each named
/// f64 variable of `vars`; `loss` recomputes the scalar loss with the variables' current values.
pub fn assert_gradients_match_finite_differences(
    vars: &VarMap,
    names: &[&str],
    loss: impl Fn() -> Tensor,
) {
    let grads = loss().backward().unwrap();
    let data = vars.data().lock().unwrap();
    for name in names {
        let var = &data[*name];
        let analytic: Vec<f64> = grads
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("{name}: no gradient"))
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let base: Vec<f64> = var.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
        let shape = var.as_tensor().shape().clone();
        let set = |values: Vec<f64>| {
            var.set(&Tensor::from_vec(values, shape.clone(), var.device()).unwrap())
                .unwrap()
        };
        for i in [0, base.len() / 2, base.len() - 1] {
            let eps = 1e-5;
            let at = |delta: f64| {
                let mut v = base.clone();
                v[i] += delta;
                set(v);
                loss().to_scalar::<f64>().unwrap()
            };
            let numeric = (at(eps) - at(-eps)) / (2.0 * eps);
            set(base.clone());
            let tol = 1e-5 + 1e-4 * numeric.abs();
            assert!(
                (numeric - analytic[i]).abs() < tol,
                "{name}[{i}]: backprop {} vs numeric {numeric}",
                analytic[i]
            );
        }
    }
}
