//! Inference: consistency 1- and 3-step, the EDM teacher's Heun sampler, DDPM and DDIM (`docs/spec/policy.md` 1.8, 4,
//! 7). Every sampler returns a normalised chunk (B, T, D_a) in [-1, 1].

use candle_core::{Result, Tensor};
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

use crate::checkpoint::NetworkKind;
use crate::config::PolicyConfig;
use crate::denoiser::{per_sample_like, student_jump, teacher_denoise};
use crate::nn::{ConditionalUnet1D, Mode};
use crate::prefix::Prefix;
use crate::rng;
use crate::schedule::ddpm::DdpmSchedule;
use crate::schedule::karras::Edm;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum SamplerKind {
    Cp1,
    Cp3,
    Heun,
    Ddpm,
    Ddim,
}

impl SamplerKind {
    /// Network (UNet) evaluations per chunk under `policy`'s schedules and `cfg`.
    pub fn network_evaluations(
        self,
        policy: &crate::config::PolicyConfig,
        cfg: &SampleConfig,
    ) -> usize {
        match self {
            SamplerKind::Cp1 => 1,
            SamplerKind::Cp3 => 3,
            // N - 1 Heun steps down the mesh, two evaluations each.
            SamplerKind::Heun => 2 * (cfg.heun_bins.unwrap_or(policy.edm.bins).max(1) - 1),
            SamplerKind::Ddpm => policy.ddpm_train_steps,
            SamplerKind::Ddim => cfg.ddim_steps,
        }
    }
}

/// The initial sample of the EDM/CP samplers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum InitialNoise {
    /// N(0, I): the reference code's "reduced variance" start (the default).
    #[default]
    Unit,
    /// N(0, sigma_max^2 I): the textbook start.
    SigmaMax,
}

/// Where the 3-step consistency sampler re-noises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Chaining {
    /// Mesh indices ceil(N/3) and ceil(2N/3): sigma 12.01 then 0.885 for N = 80 (the default).
    #[default]
    MeshIndices,
    /// The reference code's literal sigma = 27 then 54.
    LiteralSigmas,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleConfig {
    pub horizon: usize,
    pub action_dim: usize,
    #[serde(default)]
    pub initial: InitialNoise,
    #[serde(default)]
    pub chaining: Chaining,
    /// Mesh size for Heun (default: the training mesh).
    #[serde(default)]
    pub heun_bins: Option<usize>,
    #[serde(default = "default_ddim_steps")]
    pub ddim_steps: usize,
}

fn default_ddim_steps() -> usize {
    15
}

/// Standard normal noise in the dtype of `like` (the observation features, whose dtype the network runs in).
fn noise_like(rng: &mut StdRng, shape: (usize, usize, usize), like: &Tensor) -> Result<Tensor> {
    rng::randn(rng, shape, like.device())?.to_dtype(like.dtype())
}

fn initial(
    rng: &mut StdRng,
    shape: (usize, usize, usize),
    scale: f64,
    like: &Tensor,
) -> Result<Tensor> {
    noise_like(rng, shape, like)?.affine(scale, 0.0)
}

fn initial_scale(cfg: &SampleConfig, edm: &Edm) -> f64 {
    match cfg.initial {
        InitialNoise::Unit => 1.0,
        InitialNoise::SigmaMax => edm.sigma_max,
    }
}

/// A way from noise to a normalised action chunk with one network: the consistency student's one or three
/// jumps, the EDM teacher's Heun solver, the DDPM baseline's ancestral or DDIM steps.
pub trait Sampler {
    /// The kind of checkpoint whose network it samples with.
    fn network(&self) -> NetworkKind;
    /// A (1, horizon, action_dim) chunk for the observation features `obs`, continuing `prefix` where
    /// one is given (networks trained with one only).
    fn sample(
        &self,
        net: &ConditionalUnet1D,
        obs: &Tensor,
        cfg: &SampleConfig,
        prefix: Option<&Prefix>,
        rng: &mut StdRng,
    ) -> Result<Tensor>;
}

/// CP-1 and CP-3: the consistency student's jumps.
pub struct Consistency {
    pub edm: Edm,
    pub steps: usize,
}

/// The EDM teacher's Heun solver.
pub struct Heun {
    pub edm: Edm,
}

/// The DDPM baseline, sampled with every ancestral step (DDPM) or with DDIM's few.
pub struct Ddpm {
    pub schedule: DdpmSchedule,
    pub implicit: bool,
}

impl Sampler for Consistency {
    fn network(&self) -> NetworkKind {
        NetworkKind::ConsistencyStudent
    }
    fn sample(
        &self,
        net: &ConditionalUnet1D,
        obs: &Tensor,
        cfg: &SampleConfig,
        prefix: Option<&Prefix>,
        rng: &mut StdRng,
    ) -> Result<Tensor> {
        sample_consistency(net, &self.edm, obs, cfg, self.steps, prefix, rng)
    }
}

impl Sampler for Heun {
    fn network(&self) -> NetworkKind {
        NetworkKind::EdmTeacher
    }
    fn sample(
        &self,
        net: &ConditionalUnet1D,
        obs: &Tensor,
        cfg: &SampleConfig,
        prefix: Option<&Prefix>,
        rng: &mut StdRng,
    ) -> Result<Tensor> {
        sample_heun(net, &self.edm, obs, cfg, prefix, rng)
    }
}

impl Sampler for Ddpm {
    fn network(&self) -> NetworkKind {
        NetworkKind::Ddpm
    }
    fn sample(
        &self,
        net: &ConditionalUnet1D,
        obs: &Tensor,
        cfg: &SampleConfig,
        prefix: Option<&Prefix>,
        rng: &mut StdRng,
    ) -> Result<Tensor> {
        if prefix.is_some() {
            candle_core::bail!("the DDPM baseline is not conditioned on a chunk prefix");
        }
        if self.implicit {
            sample_ddim(net, &self.schedule, obs, cfg, rng)
        } else {
            sample_ddpm(net, &self.schedule, obs, cfg, rng)
        }
    }
}

impl SamplerKind {
    /// The sampler of this kind with `policy`'s constants (its EDM mesh, its DDPM schedule).
    pub fn sampler(self, policy: &PolicyConfig) -> Box<dyn Sampler> {
        let edm = policy.edm;
        let schedule = || DdpmSchedule::squaredcos_cap_v2(policy.ddpm_train_steps);
        match self {
            SamplerKind::Cp1 => Box::new(Consistency { edm, steps: 1 }),
            SamplerKind::Cp3 => Box::new(Consistency { edm, steps: 3 }),
            SamplerKind::Heun => Box::new(Heun { edm }),
            SamplerKind::Ddpm => Box::new(Ddpm {
                schedule: schedule(),
                implicit: false,
            }),
            SamplerKind::Ddim => Box::new(Ddpm {
                schedule: schedule(),
                implicit: true,
            }),
        }
    }
}

/// The re-noising levels of the 3-step consistency sampler.
pub fn chaining_sigmas(edm: &Edm, chaining: Chaining) -> [f64; 2] {
    match chaining {
        Chaining::MeshIndices => {
            let n = edm.bins;
            [edm.sigma(n.div_ceil(3)), edm.sigma((2 * n).div_ceil(3))]
        }
        Chaining::LiteralSigmas => [27.0, 54.0],
    }
}

/// Consistency sampling with `steps` network evaluations (1, or 3 with chaining).
pub fn sample_consistency(
    student: &ConditionalUnet1D,
    edm: &Edm,
    obs: &Tensor,
    cfg: &SampleConfig,
    steps: usize,
    prefix: Option<&Prefix>,
    rng: &mut StdRng,
) -> Result<Tensor> {
    let b = obs.dim(0)?;
    let shape = (b, cfg.horizon, cfg.action_dim);
    let x = initial(rng, shape, initial_scale(cfg, edm), obs)?;
    let jump = |x: &Tensor, t: f64| -> Result<Tensor> {
        student_jump(
            student,
            edm,
            x,
            &vec![t; b],
            &vec![edm.sigma_min; b],
            obs,
            prefix,
            &mut Mode::Eval,
        )?
        .clamp(-1f32, 1f32)
    };
    let mut a = jump(&x, edm.sigma_max)?;
    if steps > 1 {
        for sigma in chaining_sigmas(edm, cfg.chaining)
            .into_iter()
            .take(steps - 1)
        {
            let noisy = (&a + noise_like(rng, shape, obs)?.affine(sigma, 0.0)?)?;
            a = jump(&noisy, sigma)?;
        }
    }
    Ok(a)
}

/// The EDM teacher's Heun sampler: N - 1 steps down the mesh, 2 (N - 1) evaluations, each denoiser output
/// clamped; returns x at sigma_min. A prefix's rows are put in the initial sample, where the ODE leaves
/// them (the denoiser returns them as they are).
pub fn sample_heun(
    teacher: &ConditionalUnet1D,
    edm: &Edm,
    obs: &Tensor,
    cfg: &SampleConfig,
    prefix: Option<&Prefix>,
    rng: &mut StdRng,
) -> Result<Tensor> {
    let edm = Edm {
        bins: cfg.heun_bins.unwrap_or(edm.bins),
        ..*edm
    };
    let b = obs.dim(0)?;
    let mut x = Prefix::impose_if(
        prefix,
        initial(
            rng,
            (b, cfg.horizon, cfg.action_dim),
            initial_scale(cfg, &edm),
            obs,
        )?,
    )?;
    let mesh = edm.mesh();
    for w in mesh.windows(2) {
        let (t, u) = (vec![w[0]; b], vec![w[1]; b]);
        x = heun_step(&x, &t, &u, |x, sigma| {
            teacher_denoise(teacher, &edm, x, sigma, obs, prefix, &mut Mode::Eval)?
                .clamp(-1f32, 1f32)
        })?;
    }
    Ok(x)
}

/// One Heun step of the probability-flow ODE dx/dsigma = (x - D(x, sigma)) / sigma from t to u, per sample;
/// samples with u = t come back unchanged. Shared by the Heun sampler (clamped D) and the distillation
/// target's teacher step (unclamped D).
pub fn heun_step(
    x: &Tensor,
    t: &[f64],
    u: &[f64],
    mut denoise: impl FnMut(&Tensor, &[f64]) -> Result<Tensor>,
) -> Result<Tensor> {
    let h = per_sample_like(&t.iter().zip(u).map(|(t, u)| u - t).collect::<Vec<_>>(), x)?;
    let slope = (x - denoise(x, t)?)?.broadcast_div(&per_sample_like(t, x)?)?;
    let x_euler = (x + slope.broadcast_mul(&h)?)?;
    let slope_next = (&x_euler - denoise(&x_euler, u)?)?.broadcast_div(&per_sample_like(u, x)?)?;
    x + ((slope + slope_next)? * 0.5)?.broadcast_mul(&h)?
}

fn epsilon(unet: &ConditionalUnet1D, x: &Tensor, k: usize, obs: &Tensor) -> Result<Tensor> {
    let b = x.dim(0)?;
    let steps = Tensor::from_vec(vec![k as f32; b], b, x.device())?;
    unet.forward(x, &steps, None, obs, &mut Mode::Eval)
}

/// x_0 estimate from an epsilon prediction, clipped to [-1, 1] (clip_sample).
fn clipped_x0(x: &Tensor, eps: &Tensor, alpha_bar: f64) -> Result<Tensor> {
    ((x - (eps * (1.0 - alpha_bar).sqrt())?)? / alpha_bar.sqrt())?.clamp(-1f32, 1f32)
}

/// DDPM ancestral sampling over every training step (k = K-1 .. 0), "fixed_small" variance.
pub fn sample_ddpm(
    unet: &ConditionalUnet1D,
    sched: &DdpmSchedule,
    obs: &Tensor,
    cfg: &SampleConfig,
    rng: &mut StdRng,
) -> Result<Tensor> {
    let shape = (obs.dim(0)?, cfg.horizon, cfg.action_dim);
    let mut x = noise_like(rng, shape, obs)?;
    for k in (0..sched.train_steps()).rev() {
        let ab = sched.alphas_cumprod[k];
        let ab_prev = if k == 0 {
            1.0
        } else {
            sched.alphas_cumprod[k - 1]
        };
        let x0 = clipped_x0(&x, &epsilon(unet, &x, k, obs)?, ab)?;
        let c0 = ab_prev.sqrt() * sched.betas[k] / (1.0 - ab);
        let ct = sched.alphas[k].sqrt() * (1.0 - ab_prev) / (1.0 - ab);
        x = ((x0 * c0)? + (&x * ct)?)?;
        if k > 0 {
            let noise = noise_like(rng, shape, obs)?;
            x = (x + (noise * sched.posterior_variance(k).sqrt())?)?;
        }
    }
    Ok(x)
}

/// Deterministic DDIM (eta = 0) over `cfg.ddim_steps` steps, set_alpha_to_one.
pub fn sample_ddim(
    unet: &ConditionalUnet1D,
    sched: &DdpmSchedule,
    obs: &Tensor,
    cfg: &SampleConfig,
    rng: &mut StdRng,
) -> Result<Tensor> {
    let shape = (obs.dim(0)?, cfg.horizon, cfg.action_dim);
    let mut x = noise_like(rng, shape, obs)?;
    let stride = sched.train_steps() / cfg.ddim_steps;
    for k in sched.ddim_timesteps(cfg.ddim_steps) {
        let ab = sched.alphas_cumprod[k];
        let ab_prev = k
            .checked_sub(stride)
            .map_or(1.0, |p| sched.alphas_cumprod[p]);
        let eps = epsilon(unet, &x, k, obs)?;
        let x0 = clipped_x0(&x, &eps, ab)?;
        x = ((x0 * ab_prev.sqrt())? + (eps * (1.0 - ab_prev).sqrt())?)?;
    }
    Ok(x)
}

/// A value as its command-line flag spells it (`sigma-max`, `cp1`): what a launcher hands a child process
/// and what the child prints back, never the Debug form (`SigmaMax`), which the child would refuse.
pub fn flag_value(value: impl clap::ValueEnum) -> String {
    value
        .to_possible_value()
        .map(|v| v.get_name().to_string())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chaining_at_mesh_thirds() {
        let edm = Edm::default();
        let [a, b] = chaining_sigmas(&edm, Chaining::MeshIndices);
        assert!((a - 12.0148).abs() < 1e-3 && (b - 0.88502).abs() < 1e-4);
        assert_eq!(chaining_sigmas(&edm, Chaining::LiteralSigmas), [27.0, 54.0]);
    }
}
