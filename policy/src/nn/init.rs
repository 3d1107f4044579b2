//! A `VarMap`-backed variable store whose initial values come from a seeded generator, so the same seed
//! builds the same network (candle's own `Init` draws from its unseedable RNG).

use std::sync::Mutex;

use candle_core::{DType, Device, Result, Shape, Tensor, Var};
use candle_nn::init::{FanInOut, NormalOrUniform};
use candle_nn::{Init, VarBuilder, VarMap};
use rand::rngs::StdRng;

use crate::rng;

pub struct SeededVarMap {
    varmap: VarMap,
    rng: Mutex<StdRng>,
}

impl SeededVarMap {
    /// A var builder over `varmap` whose missing variables are drawn from `seed`.
    pub fn builder(
        varmap: &VarMap,
        seed: u64,
        dtype: DType,
        device: &Device,
    ) -> VarBuilder<'static> {
        let backend: Box<dyn candle_nn::var_builder::SimpleBackend> = Box::new(Self {
            varmap: varmap.clone(),
            rng: Mutex::new(rng::seeded(seed)),
        });
        VarBuilder::from_backend(backend, dtype, device.clone())
    }

    fn draw(&self, shape: &Shape, init: Init, device: &Device) -> Result<Tensor> {
        let mut rng = self.rng.lock().unwrap_or_else(|p| p.into_inner());
        match init {
            Init::Const(v) => Tensor::full(v as f32, shape, device),
            Init::Uniform { lo, up } => rng::uniform(&mut rng, lo, up, shape, device),
            Init::Randn { mean, stdev } => rng::randn(&mut rng, shape, device)?.affine(stdev, mean),
            Init::Kaiming {
                dist,
                fan,
                non_linearity,
            } => {
                let fan = match fan {
                    FanInOut::FanIn | FanInOut::FanOut => fan.for_shape(shape),
                };
                let std = non_linearity.gain() / (fan as f64).sqrt();
                match dist {
                    NormalOrUniform::Uniform => {
                        let bound = 3f64.sqrt() * std;
                        rng::uniform(&mut rng, -bound, bound, shape, device)
                    }
                    NormalOrUniform::Normal => {
                        rng::randn(&mut rng, shape, device)?.affine(std, 0.0)
                    }
                }
            }
        }
    }
}

impl candle_nn::var_builder::SimpleBackend for SeededVarMap {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        let mut data = self.varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        if let Some(existing) = data.get(name) {
            let t = existing.as_tensor();
            if t.shape() != &s {
                candle_core::bail!("{name}: stored shape {:?}, requested {s:?}", t.shape());
            }
            return t.to_dtype(dtype);
        }
        let value = self.draw(&s, h, dev)?.to_dtype(dtype)?;
        let var = Var::from_tensor(&value)?;
        let tensor = var.as_tensor().clone();
        data.insert(name.to_string(), var);
        Ok(tensor)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, _dev: &Device) -> Result<Tensor> {
        let data = self.varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        match data.get(name) {
            Some(v) => v.as_tensor().to_dtype(dtype),
            None => candle_core::bail!("no variable named {name}"),
        }
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.varmap
            .data()
            .lock()
            .map(|d| d.contains_key(name))
            .unwrap_or(false)
    }
}
