//! Moving weights between a trainable `VarMap` and plain tensors (frozen copies, checkpoints).

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};

/// Detached copies of every variable, by name: the weights of a frozen network (a target network or a
/// teacher), which no gradient can reach.
pub fn frozen_tensors(varmap: &VarMap) -> HashMap<String, Tensor> {
    let data = varmap.data().lock().unwrap_or_else(|p| p.into_inner());
    data.iter()
        .map(|(name, var)| (name.clone(), var.as_tensor().detach()))
        .collect()
}

/// A var builder over fixed tensors (errors name any tensor that is missing or has the wrong shape).
pub fn frozen_builder(
    tensors: HashMap<String, Tensor>,
    dtype: DType,
    device: &Device,
) -> VarBuilder<'static> {
    VarBuilder::from_tensors(tensors, dtype, device)
}
