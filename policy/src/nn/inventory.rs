//! The parameter inventory of a network (names and shapes) without initialising it: a var builder backend
//! that records every request and hands back zeros. Used for parameter counts and checkpoint checks.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use candle_core::{DType, Device, Result, Shape, Tensor};
use candle_nn::VarBuilder;

#[derive(Clone, Default)]
pub struct ParamInventory {
    shapes: Arc<Mutex<BTreeMap<String, Vec<usize>>>>,
}

impl ParamInventory {
    pub fn builder(&self) -> VarBuilder<'static> {
        let backend: Box<dyn candle_nn::var_builder::SimpleBackend> = Box::new(self.clone());
        VarBuilder::from_backend(backend, DType::F32, Device::Cpu)
    }

    /// Name -> shape, sorted by name.
    pub fn shapes(&self) -> BTreeMap<String, Vec<usize>> {
        self.shapes
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    pub fn count(&self) -> usize {
        self.shapes()
            .values()
            .map(|s| s.iter().product::<usize>())
            .sum()
    }
}

impl candle_nn::var_builder::SimpleBackend for ParamInventory {
    fn get(
        &self,
        s: Shape,
        name: &str,
        _h: candle_nn::Init,
        dtype: DType,
        dev: &Device,
    ) -> Result<Tensor> {
        self.shapes
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(name.to_string(), s.dims().to_vec());
        // Zeros are allocated lazily by the OS, so even a 255 M-parameter network costs little here.
        Tensor::zeros(s, dtype, dev)
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> Result<Tensor> {
        candle_core::bail!("{name}: the inventory has no values")
    }

    fn contains_tensor(&self, _name: &str) -> bool {
        false
    }
}
