//! The training loop shared by every method (teacher, DDPM baseline, student): AdamW on diffusers' cosine
//! schedule, Diffusion Policy's EMA of the evaluation weights (`docs/spec/policy.md` 1.7, 3.7), periodic validation, a
//! progress bar, and state that can be saved and resumed. Each step's randomness comes from (seed, step), so
//! a run resumed from its saved state is the run that was interrupted, bit for bit.

use std::collections::HashMap;

use candle_core::{Result, Tensor};
use candle_nn::VarMap;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use crate::optim::AdamW;
pub use crate::optim::{lr_factor, OptimConfig};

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

    pub fn updates(&self) -> usize {
        self.updates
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
    /// Stop after this step as if interrupted (state saved, `--resume` continues): a long run split into
    /// sessions. None: run to `steps`.
    #[serde(default)]
    pub stop_after: Option<usize>,
}

/// What a run produced. A run resumed from a saved state reports the whole run: the losses and time of
/// the parts before travel in the state (`Trainer::history`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// Mean training loss per validation interval (or over the whole run).
    pub train_losses: Vec<f64>,
    /// (step, validation loss).
    pub validation: Vec<(usize, f64)>,
    pub steps_per_s: f64,
    /// Wall time of the training loop, all parts together.
    pub seconds: f64,
}

/// The counters of a saved training state (its tensors travel separately, see `Trainer::state`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StateCounters {
    pub step: usize,
    pub optimizer_updates: usize,
    pub ema_updates: usize,
}

/// The randomness of step `k` of a run seeded `seed`: independent of how the run got to step k.
pub fn step_rng(seed: u64, k: usize) -> StdRng {
    // splitmix64's increment keeps nearby (seed, k) pairs far apart.
    crate::rng::seeded(seed ^ (k as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

pub struct Trainer {
    vars: VarMap,
    run: RunConfig,
    opt: AdamW,
    ema: Option<Ema>,
    step: usize,
    /// The report so far, saved with every checkpoint so that a resumed run reports all of it.
    history: TrainReport,
}

impl Trainer {
    pub fn new(vars: &VarMap, run: &RunConfig) -> Result<Self> {
        Ok(Self {
            vars: vars.clone(),
            run: run.clone(),
            opt: AdamW::new(vars, run.optim)?,
            ema: run.ema.map(|(power, max)| Ema::new(power, max)),
            step: 0,
            history: TrainReport::default(),
        })
    }

    /// Steps done so far.
    pub fn step(&self) -> usize {
        self.step
    }

    /// Losses, validation and time up to the current step (to save beside `state`).
    pub fn history(&self) -> &TrainReport {
        &self.history
    }

    /// Continues the report of the run a state came from (`history` of the run that saved it).
    pub fn restore_history(&mut self, history: TrainReport) {
        self.history = history;
    }

    pub fn ema(&self) -> Option<&Ema> {
        self.ema.as_ref()
    }

    /// The weights to evaluate and ship: the EMA's when there is one, the raw ones otherwise.
    pub fn eval_weights(&self) -> HashMap<String, Tensor> {
        match &self.ema {
            Some(e) if e.updates > 0 => e.weights.clone(),
            _ => crate::nn::store::frozen_tensors(&self.vars),
        }
    }

    /// Everything a resume needs: raw weights (`var.`), optimizer moments (`adam.`), EMA weights (`ema.`).
    pub fn state(&self) -> (StateCounters, HashMap<String, Tensor>) {
        let mut tensors: HashMap<String, Tensor> = crate::nn::store::frozen_tensors(&self.vars)
            .into_iter()
            .map(|(k, v)| (format!("var.{k}"), v))
            .collect();
        tensors.extend(self.opt.state());
        if let Some(e) = &self.ema {
            tensors.extend(
                e.weights
                    .iter()
                    .map(|(k, v)| (format!("ema.{k}"), v.clone())),
            );
        }
        let counters = StateCounters {
            step: self.step,
            optimizer_updates: self.opt.updates(),
            ema_updates: self.ema.as_ref().map_or(0, |e| e.updates),
        };
        (counters, tensors)
    }

    /// Continues from a state saved by `state` (same variables, same run settings).
    pub fn restore(
        &mut self,
        counters: StateCounters,
        tensors: &HashMap<String, Tensor>,
    ) -> Result<()> {
        {
            let data = self.vars.data().lock().unwrap_or_else(|p| p.into_inner());
            for (name, var) in data.iter() {
                let key = format!("var.{name}");
                let t = tensors.get(&key).ok_or_else(|| {
                    candle_core::Error::Msg(format!("training state `{key}` is missing"))
                })?;
                if t.dims() != var.dims() {
                    candle_core::bail!(
                        "training state `{key}` has shape {:?}, the variable {:?}",
                        t.dims(),
                        var.dims()
                    );
                }
                var.set(t)?;
            }
        }
        self.opt.restore(tensors, counters.optimizer_updates)?;
        if let Some(e) = self.ema.as_mut() {
            e.updates = counters.ema_updates;
            e.weights = tensors
                .iter()
                .filter_map(|(k, v)| k.strip_prefix("ema.").map(|n| (n.to_string(), v.clone())))
                .collect();
            if e.updates > 0 && e.weights.len() != self.vars.all_vars().len() {
                candle_core::bail!(
                    "training state has EMA weights for {} of {} variables",
                    e.weights.len(),
                    self.vars.all_vars().len()
                );
            }
        }
        self.step = counters.step;
        Ok(())
    }

    /// Trains up to `run.steps` (or `run.stop_after`), calling `checkpoint` every `checkpoint_every` steps (0: never) and at the end.
    pub fn run(
        &mut self,
        bar: &indicatif::ProgressBar,
        mut step_loss: impl FnMut(usize, &mut StdRng) -> Result<Tensor>,
        mut validate: impl FnMut(&Trainer) -> Result<Option<f64>>,
        checkpoint_every: usize,
        mut checkpoint: impl FnMut(&Trainer) -> Result<()>,
    ) -> Result<TrainReport> {
        let run = self.run.clone();
        let start = std::time::Instant::now();
        let first = self.step;
        // Earlier parts of this run: their time, and how many steps that time covers (a state saved before
        // histories were kept has none, so its steps are left out of the rate).
        let seconds_before = self.history.seconds;
        let steps_before = self.history.steps_per_s * seconds_before;
        let (mut acc, mut n) = (0.0, 0usize);
        bar.set_length(run.steps as u64);
        bar.set_position(first as u64);
        let end = run.stop_after.map_or(run.steps, |s| s.min(run.steps));
        while self.step < end {
            let k = self.step;
            let loss = step_loss(k, &mut step_rng(run.seed, k))?;
            let value = loss.to_scalar::<f32>()? as f64;
            if !value.is_finite() {
                candle_core::bail!("training diverged at step {k}: loss {value}");
            }
            self.opt
                .set_learning_rate(run.optim.lr * lr_factor(k, run.optim.warmup_steps, run.steps));
            self.opt.backward_step(&loss)?;
            if let Some(e) = self.ema.as_mut() {
                e.update(&self.vars)?;
            }
            self.step += 1;
            acc += value;
            n += 1;
            bar.inc(1);
            let rate = (self.step - first) as f64 / start.elapsed().as_secs_f64();
            self.history.seconds = seconds_before + start.elapsed().as_secs_f64();
            self.history.steps_per_s =
                (steps_before + (self.step - first) as f64) / self.history.seconds.max(1e-9);
            bar.set_message(format!("loss {:.4} | {rate:.2} steps/s", acc / n as f64));
            let last = self.step == end;
            if (run.validate_every > 0 && self.step % run.validate_every == 0) || last {
                self.history.train_losses.push(acc / n as f64);
                (acc, n) = (0.0, 0);
                let validation = validate(self)?;
                if let Some(v) = validation {
                    bar.println(format!("step {}: validation loss {v:.4}", self.step));
                    self.history.validation.push((self.step, v));
                }
                if bar.is_hidden() {
                    // No terminal (a nohup'd run): the log still shows how training goes.
                    let train = self
                        .history
                        .train_losses
                        .last()
                        .copied()
                        .unwrap_or(f64::NAN);
                    let val = validation.map_or("-".to_string(), |v| format!("{v:.4}"));
                    eprintln!(
                        "step {}/{}: train loss {train:.4}, validation loss {val}, {rate:.2} steps/s",
                        self.step, run.steps
                    );
                }
            }
            if (checkpoint_every > 0 && self.step % checkpoint_every == 0) || last {
                checkpoint(self)?;
            }
        }
        Ok(self.history.clone())
    }
}

/// A whole run without checkpoints: the loop the learning tests and the bench use.
pub fn run_training(
    vars: &VarMap,
    run: &RunConfig,
    bar: &indicatif::ProgressBar,
    step_loss: impl FnMut(usize, &mut StdRng) -> Result<Tensor>,
    mut validate: impl FnMut() -> Result<Option<f64>>,
) -> Result<(TrainReport, Option<Ema>)> {
    let mut trainer = Trainer::new(vars, run)?;
    let report = trainer.run(bar, step_loss, |_| validate(), 0, |_| Ok(()))?;
    Ok((report, trainer.ema))
}

/// A progress bar for training runs (hidden when stderr is not a terminal).
pub fn progress_bar(label: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} {msg} (eta {eta})",
        )
        .expect("valid template"),
    );
    bar.set_prefix(label.to_string());
    bar
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn step_randomness_depends_on_seed_and_step_only() {
        use rand::Rng;
        let a: u64 = step_rng(3, 10).random();
        let b: u64 = step_rng(3, 10).random();
        let c: u64 = step_rng(3, 11).random();
        let d: u64 = step_rng(4, 10).random();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }
}
