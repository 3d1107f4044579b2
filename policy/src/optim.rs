//! AdamW (PyTorch's update, as candle's) with state we can save: candle's `AdamW` keeps its moments private,
//! and a resumed run must continue with the same moments to be the run it interrupted.

use std::collections::HashMap;

use candle_core::{backprop::GradStore, Result, Tensor, Var};
use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OptimConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
    pub warmup_steps: usize,
}

impl Default for OptimConfig {
    /// Diffusion Policy's (docs/spec/policy.md 1.7).
    fn default() -> Self {
        Self {
            lr: 1e-4,
            beta1: 0.95,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 1e-6,
            warmup_steps: 500,
        }
    }
}

/// diffusers' cosine schedule with linear warmup: k / warmup, then max(0, (1 + cos(pi p)) / 2) with
/// p = (k - warmup) / (total - warmup); p may pass 1 (the student's schedule is sized shorter than its run).
pub fn lr_factor(step: usize, warmup: usize, total: usize) -> f64 {
    if step < warmup {
        return step as f64 / warmup.max(1) as f64;
    }
    let p = (step - warmup) as f64 / (total.saturating_sub(warmup)).max(1) as f64;
    (0.5 * (1.0 + (std::f64::consts::PI * p).cos())).max(0.0)
}

struct Slot {
    name: String,
    var: Var,
    m: Var,
    v: Var,
}

pub struct AdamW {
    cfg: OptimConfig,
    lr: f64,
    slots: Vec<Slot>,
    /// Updates done (PyTorch's `step`, used in the bias corrections).
    t: usize,
}

impl AdamW {
    /// Over every variable of `varmap`, in name order (VarMap iterates in hash order), moments at zero.
    pub fn new(varmap: &VarMap, cfg: OptimConfig) -> Result<Self> {
        let data = varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        let mut named: Vec<_> = data.iter().collect();
        named.sort_by(|a, b| a.0.cmp(b.0));
        let slots = named
            .into_iter()
            .map(|(name, var)| {
                let zeros = || Var::zeros(var.shape(), var.dtype(), var.device());
                Ok(Slot {
                    name: name.clone(),
                    var: var.clone(),
                    m: zeros()?,
                    v: zeros()?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            cfg,
            lr: cfg.lr,
            slots,
            t: 0,
        })
    }

    pub fn set_learning_rate(&mut self, lr: f64) {
        self.lr = lr;
    }

    pub fn updates(&self) -> usize {
        self.t
    }

    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        let grads = loss.backward()?;
        self.step(&grads)
    }

    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.t += 1;
        let c = &self.cfg;
        let decay = 1.0 - self.lr * c.weight_decay;
        let bias1 = 1.0 - c.beta1.powi(self.t as i32);
        let bias2 = 1.0 - c.beta2.powi(self.t as i32);
        for s in &self.slots {
            let Some(g) = grads.get(s.var.as_tensor()) else {
                continue;
            };
            if in_place::applies(&s.var, g) {
                let g = g.contiguous()?;
                s.m.inplace_op2(
                    &g,
                    &in_place::Moment {
                        beta: c.beta1,
                        square: false,
                    },
                )?;
                s.v.inplace_op2(
                    &g,
                    &in_place::Moment {
                        beta: c.beta2,
                        square: true,
                    },
                )?;
                let step = in_place::Step {
                    decay,
                    lr: self.lr,
                    bias1,
                    bias2,
                    eps: c.eps,
                };
                s.var.inplace_op3(s.m.as_tensor(), s.v.as_tensor(), &step)?;
                continue;
            }
            let m = ((s.m.as_tensor() * c.beta1)? + (g * (1.0 - c.beta1))?)?;
            let v = ((s.v.as_tensor() * c.beta2)? + (g.sqr()? * (1.0 - c.beta2))?)?;
            let m_hat = (&m / bias1)?;
            let v_hat = (&v / bias2)?;
            let update = (m_hat / (v_hat.sqrt()? + c.eps)?)?;
            let next = ((s.var.as_tensor() * decay)? - (update * self.lr)?)?;
            s.m.set(&m)?;
            s.v.set(&v)?;
            s.var.set(&next)?;
        }
        Ok(())
    }

    /// The moments by name (`adam.m.<var>`, `adam.v.<var>`), to save beside the weights.
    pub fn state(&self) -> HashMap<String, Tensor> {
        self.slots
            .iter()
            .flat_map(|s| {
                [
                    (format!("adam.m.{}", s.name), s.m.as_tensor().detach()),
                    (format!("adam.v.{}", s.name), s.v.as_tensor().detach()),
                ]
            })
            .collect()
    }

    /// Restores moments saved by `state` and the update count; every variable's moments must be there.
    pub fn restore(&mut self, state: &HashMap<String, Tensor>, updates: usize) -> Result<()> {
        for s in &self.slots {
            for (kind, var) in [("m", &s.m), ("v", &s.v)] {
                let key = format!("adam.{kind}.{}", s.name);
                let t = state.get(&key).ok_or_else(|| {
                    candle_core::Error::Msg(format!("optimizer state `{key}` is missing"))
                })?;
                if t.dims() != var.dims() {
                    candle_core::bail!(
                        "optimizer state `{key}` has shape {:?}, the variable {:?}",
                        t.dims(),
                        var.dims()
                    );
                }
                var.set(&t.to_dtype(var.dtype())?)?;
            }
        }
        self.t = updates;
        Ok(())
    }
}

/// The update as three passes over memory in place, for f32 variables on the CPU. The tensor expression
/// above allocates a dozen temporaries per variable and was a sixth of a `lite` training step.
mod in_place {
    use candle_core::{bail, CpuStorage, InplaceOp2, InplaceOp3, Layout, Result, Tensor, Var};

    use crate::nn::cpu_f32::{storage_slice, storage_slice_mut};

    pub fn applies(var: &Var, grad: &Tensor) -> bool {
        var.device().is_cpu()
            && var.dtype() == candle_core::DType::F32
            && grad.dtype() == candle_core::DType::F32
            && var.is_contiguous()
    }

    /// A moment estimate: m <- beta m + (1 - beta) g, or with g squared.
    pub struct Moment {
        pub beta: f64,
        pub square: bool,
    }

    impl InplaceOp2 for Moment {
        fn name(&self) -> &'static str {
            "adamw-moment"
        }

        fn cpu_fwd(
            &self,
            m: &mut CpuStorage,
            lm: &Layout,
            g: &CpuStorage,
            lg: &Layout,
        ) -> Result<()> {
            let (m, g) = (
                storage_slice_mut(m, lm, self.name())?,
                storage_slice(g, lg, self.name())?,
            );
            if m.len() != g.len() {
                bail!(
                    "adamw-moment: {} moments for {} gradients",
                    m.len(),
                    g.len()
                );
            }
            let (keep, add) = (self.beta as f32, (1.0 - self.beta) as f32);
            if self.square {
                m.iter_mut()
                    .zip(g)
                    .for_each(|(m, g)| *m = *m * keep + g * g * add);
            } else {
                m.iter_mut()
                    .zip(g)
                    .for_each(|(m, g)| *m = *m * keep + g * add);
            }
            Ok(())
        }
    }

    /// The decoupled-decay step: w <- w decay - lr m_hat / (sqrt(v_hat) + eps).
    pub struct Step {
        pub decay: f64,
        pub lr: f64,
        pub bias1: f64,
        pub bias2: f64,
        pub eps: f64,
    }

    impl InplaceOp3 for Step {
        fn name(&self) -> &'static str {
            "adamw-step"
        }

        fn cpu_fwd(
            &self,
            w: &mut CpuStorage,
            lw: &Layout,
            m: &CpuStorage,
            lm: &Layout,
            v: &CpuStorage,
            lv: &Layout,
        ) -> Result<()> {
            let w = storage_slice_mut(w, lw, self.name())?;
            let (m, v) = (
                storage_slice(m, lm, self.name())?,
                storage_slice(v, lv, self.name())?,
            );
            if w.len() != m.len() || w.len() != v.len() {
                bail!(
                    "adamw-step: {} weights, {} and {} moments",
                    w.len(),
                    m.len(),
                    v.len()
                );
            }
            let (decay, lr, eps) = (self.decay as f32, self.lr as f32, self.eps as f32);
            let (inv1, inv2) = ((1.0 / self.bias1) as f32, (1.0 / self.bias2) as f32);
            for ((w, m), v) in w.iter_mut().zip(m).zip(v) {
                *w = *w * decay - lr * (m * inv1) / ((v * inv2).sqrt() + eps);
            }
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn cosine_with_warmup() {
        assert_eq!(lr_factor(0, 500, 10_500), 0.0);
        assert_eq!(lr_factor(250, 500, 10_500), 0.5);
        assert_eq!(lr_factor(500, 500, 10_500), 1.0);
        assert!((lr_factor(5_500, 500, 10_500) - 0.5).abs() < 1e-12);
        assert!(lr_factor(10_500, 500, 10_500).abs() < 1e-12);
        // the student's schedule sized for 400 of 500 epochs rises again to ~0.146 (docs/spec/policy.md 3.7)
        let steps_per_epoch = 100;
        let f = lr_factor(500 * steps_per_epoch, 500, 400 * steps_per_epoch);
        assert!((f - 0.146).abs() < 0.01, "{f}");
    }

    /// Same trajectory as candle's AdamW, which implements PyTorch's update: in f32 through the in-place
    /// update, in f64 through the tensor expression.
    #[test]
    fn matches_candles_adamw() {
        for dtype in [candle_core::DType::F32, candle_core::DType::F64] {
            matches_candles_adamw_in(dtype);
        }
    }

    fn matches_candles_adamw_in(dtype: candle_core::DType) {
        use candle_nn::Optimizer;
        let dev = Device::Cpu;
        let cfg = OptimConfig {
            lr: 0.05,
            weight_decay: 0.01,
            ..Default::default()
        };
        let ours_map = VarMap::new();
        let w0 = Tensor::new(&[1.0f32, -2.0, 0.5], &dev)
            .unwrap()
            .to_dtype(dtype)
            .unwrap();
        let ours_var = Var::from_tensor(&w0).unwrap();
        ours_map
            .data()
            .lock()
            .unwrap()
            .insert("w".into(), ours_var.clone());
        let theirs_var = Var::from_tensor(&w0).unwrap();
        let mut ours = AdamW::new(&ours_map, cfg).unwrap();
        let mut theirs = candle_nn::AdamW::new(
            vec![theirs_var.clone()],
            candle_nn::ParamsAdamW {
                lr: cfg.lr,
                beta1: cfg.beta1,
                beta2: cfg.beta2,
                eps: cfg.eps,
                weight_decay: cfg.weight_decay,
            },
        )
        .unwrap();
        let target = Tensor::new(&[0.3f32, 0.1, -0.4], &dev)
            .unwrap()
            .to_dtype(dtype)
            .unwrap();
        for _ in 0..20 {
            let loss = |v: &Var| (v.as_tensor() - &target).unwrap().sqr().unwrap().sum_all();
            ours.backward_step(&loss(&ours_var).unwrap()).unwrap();
            theirs.backward_step(&loss(&theirs_var).unwrap()).unwrap();
        }
        let d = crate::testing::max_abs_diff(ours_var.as_tensor(), theirs_var.as_tensor());
        assert!(d < 1e-6, "{dtype:?}: {d}");
        assert_eq!(ours.updates(), 20);
        let state = ours.state();
        assert_eq!(state.len(), 2);
        let mut fresh = AdamW::new(&ours_map, cfg).unwrap();
        fresh.restore(&state, 20).unwrap();
        assert!(fresh
            .restore(&HashMap::new(), 0)
            .unwrap_err()
            .to_string()
            .contains("adam.m.w"));
    }
}
