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
    /// Diffusion Policy's (policy.md 1.7).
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
        // the student's schedule sized for 400 of 500 epochs rises again to ~0.146 (policy.md 3.7)
        let steps_per_epoch = 100;
        let f = lr_factor(500 * steps_per_epoch, 500, 400 * steps_per_epoch);
        assert!((f - 0.146).abs() < 0.01, "{f}");
    }

    /// Same trajectory as candle's AdamW, which implements PyTorch's update.
    #[test]
    fn matches_candles_adamw() {
        use candle_nn::Optimizer;
        let dev = Device::Cpu;
        let cfg = OptimConfig {
            lr: 0.05,
            weight_decay: 0.01,
            ..Default::default()
        };
        let ours_map = VarMap::new();
        let w0 = Tensor::new(&[1.0f32, -2.0, 0.5], &dev).unwrap();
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
        let target = Tensor::new(&[0.3f32, 0.1, -0.4], &dev).unwrap();
        for _ in 0..20 {
            let loss = |v: &Var| (v.as_tensor() - &target).unwrap().sqr().unwrap().sum_all();
            ours.backward_step(&loss(&ours_var).unwrap()).unwrap();
            theirs.backward_step(&loss(&theirs_var).unwrap()).unwrap();
        }
        let d = (ours_var.as_tensor() - theirs_var.as_tensor())
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(d < 1e-6, "{d}");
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
