//! Helpers shared by the policy's integration tests.
#![allow(dead_code)]

use candle_core::{DType, Tensor};
use candle_nn::VarMap;

pub mod jobs;
pub mod two_modes;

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

/// A checkpoint of randomly initialised networks (UNet seed 1, encoder seed 2) with fixed normalisers:
/// state in [-1, 1], action column i in [-1 - i, 2 + i]. Saved and loaded back, so it is what a file gives.
pub fn random_checkpoint(
    config: &policy::config::PolicyConfig,
    kind: policy::checkpoint::NetworkKind,
) -> policy::checkpoint::Checkpoint {
    use policy::checkpoint::{Checkpoint, CheckpointMeta, Normalizers, FORMAT_VERSION};
    use policy::nn::init::SeededVarMap;
    let dev = candle_core::Device::Cpu;
    let meta = CheckpointMeta {
        format_version: FORMAT_VERSION,
        kind,
        step: 0,
        seed: 0,
        config: config.clone(),
    };
    let unet_vars = VarMap::new();
    policy::nn::ConditionalUnet1D::new(
        &meta.unet_config(),
        SeededVarMap::builder(&unet_vars, 1, DType::F32, &dev),
    )
    .unwrap();
    let enc_vars = VarMap::new();
    policy::nn::observation::ObservationEncoder::new(
        config,
        SeededVarMap::builder(&enc_vars, 2, DType::F32, &dev),
    )
    .unwrap();
    let lo: Vec<f64> = (0..13).map(|i| -1.0 - i as f64).collect();
    let hi: Vec<f64> = (0..13).map(|i| 2.0 + i as f64).collect();
    let normalizers = Normalizers {
        state: policy::normalizer::Normalizer::fit(
            &bus::layout::STATE_NAMES,
            &[vec![-1.0; 11], vec![1.0; 11]],
        )
        .unwrap(),
        action: policy::normalizer::Normalizer::fit(&bus::layout::ACTION_NAMES, &[lo, hi]).unwrap(),
    };
    let dir = tempfile::tempdir().unwrap();
    Checkpoint::from_varmap(meta, normalizers, &unet_vars)
        .with_encoder(&enc_vars)
        .save(dir.path())
        .unwrap();
    Checkpoint::load(dir.path(), &dev).unwrap()
}
