//! Moving weights between a trainable `VarMap` and plain tensors (frozen copies, checkpoints).

use std::collections::HashMap;

use candle_core::{DType, Device, Shape, Tensor};
use candle_nn::{Init, VarBuilder, VarMap};

/// Detached copies of every variable, by name: the weights of a frozen network (a target network or a
/// teacher), which no gradient can reach.
pub fn frozen_tensors(varmap: &VarMap) -> HashMap<String, Tensor> {
    let data = varmap.data().lock().unwrap_or_else(|p| p.into_inner());
    data.iter()
        .map(|(name, var)| (name.clone(), var.as_tensor().detach()))
        .collect()
}

/// A var builder over fixed tensors (errors name any tensor that is missing or has the wrong shape).
///
/// Activations are always f32. `weights` is the precision the weight matrices (every tensor of two or more
/// dimensions: convolution kernels and linear layers) are stored in: f32, or f16/bf16 to halve the bytes
/// the batch-1 kernels stream (`skinny`); biases and norm parameters stay f32.
pub fn frozen_builder(
    tensors: HashMap<String, Tensor>,
    weights: DType,
    device: &Device,
) -> VarBuilder<'static> {
    VarBuilder::from_backend(
        Box::new(StoredWeights { tensors, weights }),
        DType::F32,
        device.clone(),
    )
}

/// The tensors of a frozen network, with matrices narrowed to `weights`.
struct StoredWeights {
    tensors: HashMap<String, Tensor>,
    weights: DType,
}

impl StoredWeights {
    fn precision(&self, shape: &Shape, activations: DType) -> DType {
        if shape.rank() >= 2 {
            self.weights
        } else {
            activations
        }
    }

    fn lookup(&self, name: &str) -> candle_core::Result<&Tensor> {
        self.tensors.get(name).ok_or_else(|| {
            candle_core::Error::CannotFindTensor {
                path: name.to_string(),
            }
            .bt()
        })
    }
}

impl candle_nn::var_builder::SimpleBackend for StoredWeights {
    fn get(
        &self,
        shape: Shape,
        name: &str,
        _: Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let tensor = self.lookup(name)?;
        if tensor.shape() != &shape {
            Err(candle_core::Error::UnexpectedShape {
                msg: format!("shape mismatch for {name}"),
                expected: shape.clone(),
                got: tensor.shape().clone(),
            }
            .bt())?
        }
        tensor
            .to_device(dev)?
            .to_dtype(self.precision(&shape, dtype))
    }

    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        let tensor = self.lookup(name)?;
        tensor
            .to_device(dev)?
            .to_dtype(self.precision(tensor.shape(), dtype))
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matrices_take_the_weight_precision_and_vectors_stay_f32() {
        let dev = Device::Cpu;
        let tensors = HashMap::from([
            (
                "m".to_string(),
                Tensor::ones((3, 2), DType::F32, &dev).unwrap(),
            ),
            ("v".to_string(), Tensor::ones(3, DType::F32, &dev).unwrap()),
        ]);
        let vb = frozen_builder(tensors, DType::BF16, &dev);
        assert_eq!(vb.get((3, 2), "m").unwrap().dtype(), DType::BF16);
        assert_eq!(vb.get(3, "v").unwrap().dtype(), DType::F32);
        assert!(vb.get((2, 3), "m").is_err(), "a wrong shape is refused");
        assert!(vb.get(3, "missing").is_err());
    }
}
