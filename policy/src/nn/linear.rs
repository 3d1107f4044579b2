//! Linear(in -> out) with bias, PyTorch's layout and names (`weight` (out, in), `bias`).
//!
//! Training goes through candle's own layer. At inference on the CPU a batch of a few rows is exactly the
//! shape of `skinny`: `y = W x` against each row, the weight read once (the FiLM layers of the UNet take one
//! row per evaluation), and there the weight may be stored in f16 or bf16.

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::{cpu_f32, skinny};

pub struct Linear(candle_nn::Linear);

impl Linear {
    /// candle's `linear`: the same parameters, initialisation and names.
    pub fn new(in_dim: usize, out_dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self(candle_nn::linear(in_dim, out_dim, vb)?))
    }

    pub fn weight(&self) -> &Tensor {
        self.0.weight()
    }

    /// The dtype of the activations the layer takes and gives: its bias's (a weight may be stored narrower,
    /// `store::frozen_builder`; a bias never is).
    pub fn activation_dtype(&self) -> candle_core::DType {
        self.0.bias().unwrap_or(self.0.weight()).dtype()
    }

    /// x: (B, in) -> (B, out).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let weight = self.0.weight();
        if let [rows, _] = *x.dims() {
            if cpu_f32::inference_with_weight(x, weight) && skinny::suits(weight.dtype(), rows) {
                let y = skinny::rows_times_transposed(x, weight)?;
                return match self.0.bias() {
                    Some(bias) => y.broadcast_add(bias),
                    None => Ok(y),
                };
            }
        }
        if weight.dtype() == x.dtype() {
            return self.0.forward(x);
        }
        candle_nn::Linear::new(cpu_f32::widened(weight, x)?, self.0.bias().cloned()).forward(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::store::frozen_builder;
    use candle_core::{DType, Device};
    use std::collections::HashMap;

    fn ramp(len: usize, mul: usize, dims: &[usize]) -> Tensor {
        let v: Vec<f32> = (0..len)
            .map(|i| ((i * mul % 89) as f32 - 44.0) / 44.0)
            .collect();
        Tensor::from_vec(v, dims, &Device::Cpu).unwrap()
    }

    #[test]
    fn every_path_and_weight_precision_gives_candles_result() {
        let (i, o) = (37, 21);
        let tensors = HashMap::from([
            ("weight".to_string(), ramp(o * i, 31, &[o, i])),
            ("bias".to_string(), ramp(o, 7, &[o])),
        ]);
        let want_layer =
            candle_nn::Linear::new(tensors["weight"].clone(), Some(tensors["bias"].clone()));
        // 1 and 3 rows take the streaming kernel; 40 rows candle's product.
        for rows in [1, 3, 40] {
            let x = ramp(rows * i, 17, &[rows, i]);
            let want = want_layer.forward(&x).unwrap();
            for (dtype, tol) in [(DType::F32, 1e-5), (DType::F16, 1e-2), (DType::BF16, 5e-2)] {
                let layer = Linear::new(i, o, frozen_builder(tensors.clone(), dtype, &Device::Cpu))
                    .unwrap();
                assert_eq!(layer.weight().dtype(), dtype);
                let got = layer.forward(&x).unwrap();
                assert_eq!(got.dims(), &[rows, o]);
                let worst = (got - &want)
                    .unwrap()
                    .abs()
                    .unwrap()
                    .max_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap();
                assert!(worst < tol, "{rows} rows, {dtype:?}: {worst}");
            }
        }
    }
}
