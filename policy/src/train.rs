//! Optimisation pieces shared by teacher and student training: AdamW settings, diffusers' cosine schedule
//! with warmup, and Diffusion Policy's EMA of the evaluation weights (`policy.md` 1.7, 3.7).

use std::collections::HashMap;

use candle_core::{Result, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarMap};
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

impl OptimConfig {
    /// AdamW over every variable of `varmap`, in name order (VarMap iterates in hash order).
    pub fn adamw(&self, varmap: &VarMap) -> Result<AdamW> {
        let data = varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        let mut named: Vec<_> = data.iter().collect();
        named.sort_by(|a, b| a.0.cmp(b.0));
        let vars = named.into_iter().map(|(_, v)| v.clone()).collect();
        AdamW::new(
            vars,
            ParamsAdamW {
                lr: self.lr,
                beta1: self.beta1,
                beta2: self.beta2,
                eps: self.eps,
                weight_decay: self.weight_decay,
            },
        )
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

/// One optimiser step at the scheduled learning rate.
pub fn step(
    opt: &mut AdamW,
    cfg: &OptimConfig,
    step: usize,
    total: usize,
    loss: &Tensor,
) -> Result<()> {
    opt.set_learning_rate(cfg.lr * lr_factor(step, cfg.warmup_steps, total));
    opt.backward_step(loss)
}

/// Exponential moving average of the weights for evaluation: decay 0 for the first two updates, then
/// min(max_decay, 1 - n^-power).
pub struct Ema {
    power: f64,
    max_decay: f64,
    updates: usize,
    weights: HashMap<String, Tensor>,
}

impl Ema {
    pub fn new(power: f64, max_decay: f64) -> Self {
        Self {
            power,
            max_decay,
            updates: 0,
            weights: HashMap::new(),
        }
    }

    pub fn decay(&self) -> f64 {
        let n = self.updates as f64;
        if self.updates <= 1 {
            0.0
        } else {
            (1.0 - n.powf(-self.power)).min(self.max_decay)
        }
    }

    pub fn update(&mut self, varmap: &VarMap) -> Result<()> {
        let decay = self.decay();
        let data = varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        for (name, var) in data.iter() {
            let current = var.as_tensor().detach();
            let next = match self.weights.get(name) {
                Some(avg) if decay > 0.0 => ((avg * decay)? + (current * (1.0 - decay))?)?,
                _ => current.copy()?,
            };
            self.weights.insert(name.clone(), next);
        }
        self.updates += 1;
        Ok(())
    }

    pub fn weights(&self) -> &HashMap<String, Tensor> {
        &self.weights
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn ema_decay_schedule() {
        let mut ema = Ema::new(0.75, 0.9999);
        let vm = VarMap::new();
        assert_eq!(ema.decay(), 0.0);
        ema.update(&vm).unwrap();
        assert_eq!(ema.decay(), 0.0);
        ema.update(&vm).unwrap();
        assert!((ema.decay() - (1.0 - 2f64.powf(-0.75))).abs() < 1e-12);
    }
}

/// How long and how to train.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    pub steps: usize,
    pub seed: u64,
    pub optim: OptimConfig,
    /// Evaluation-weight EMA (power, max decay); None for no EMA (the student uses its raw weights).
    pub ema: Option<(f64, f64)>,
    /// Validation every this many steps (0: never).
    pub validate_every: usize,
}

/// What a run produced.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// Mean training loss per validation interval (or over the whole run).
    pub train_losses: Vec<f64>,
    /// (step, validation loss).
    pub validation: Vec<(usize, f64)>,
    pub steps_per_s: f64,
    pub seconds: f64,
}

/// The loop shared by every method: seeded per-step randomness, AdamW on the cosine schedule, optional EMA,
/// periodic validation, a progress bar with loss and steps/s. The method supplies the loss of one step.
pub fn run_training(
    vars: &VarMap,
    run: &RunConfig,
    bar: &indicatif::ProgressBar,
    mut step_loss: impl FnMut(usize, &mut rand::rngs::StdRng) -> Result<Tensor>,
    mut validate: impl FnMut() -> Result<Option<f64>>,
) -> Result<(TrainReport, Option<Ema>)> {
    let mut opt = run.optim.adamw(vars)?;
    let mut ema = run.ema.map(|(power, max)| Ema::new(power, max));
    let mut rng = crate::rng::seeded(run.seed);
    let start = std::time::Instant::now();
    let mut report = TrainReport::default();
    let (mut acc, mut n) = (0.0, 0usize);
    bar.set_length(run.steps as u64);
    for k in 0..run.steps {
        let loss = step_loss(k, &mut rng)?;
        let value = loss.to_scalar::<f32>()? as f64;
        if !value.is_finite() {
            candle_core::bail!("training diverged at step {k}: loss {value}");
        }
        step(&mut opt, &run.optim, k, run.steps, &loss)?;
        if let Some(e) = ema.as_mut() {
            e.update(vars)?;
        }
        acc += value;
        n += 1;
        bar.inc(1);
        let rate = (k + 1) as f64 / start.elapsed().as_secs_f64();
        bar.set_message(format!("loss {:.4} | {rate:.1} steps/s", acc / n as f64));
        let last = k + 1 == run.steps;
        if (run.validate_every > 0 && (k + 1) % run.validate_every == 0) || last {
            report.train_losses.push(acc / n as f64);
            (acc, n) = (0.0, 0);
            if let Some(v) = validate()? {
                report.validation.push((k + 1, v));
            }
        }
    }
    report.seconds = start.elapsed().as_secs_f64();
    report.steps_per_s = run.steps as f64 / report.seconds.max(1e-9);
    Ok((report, ema))
}

/// A progress bar for training runs (hidden when stderr is not a terminal).
pub fn progress_bar(label: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg}")
            .expect("valid template"),
    );
    bar.set_prefix(label.to_string());
    bar
}
