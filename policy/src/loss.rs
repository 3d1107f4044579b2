//! Training objectives: the EDM teacher's weighted DSM, DDPM's epsilon MSE and the CTM-local consistency
//! distillation loss with its DSM auxiliary term (`docs/spec/policy.md` 1.5, 3, 7.1).

use candle_core::{Result, Tensor, D};
use rand::rngs::StdRng;
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::ctm::{CtmIndices, Objective};
use crate::denoiser::{per_sample, student_jump, teacher_denoise};
use crate::nn::{ConditionalUnet1D, Mode};
use crate::prefix::Prefix;
use crate::rng;
use crate::schedule::ddpm::DdpmSchedule;
use crate::schedule::karras::{Distance, Edm};

/// Elementwise loss of the error `e` (B, T, D) under `distance`, same shape.
pub fn distance(e: &Tensor, kind: Distance, c: f64) -> Result<Tensor> {
    match kind {
        Distance::ElementwiseSquaredHuber => (e.sqr()?.sqr()? + c * c)?.sqrt()? - c,
        Distance::L2 => e.sqr(),
        Distance::PseudoHuber => {
            // per sample: sqrt(||e||^2 + c^2) - c, spread evenly over the sample's elements so that the mean
            // over B x T x D is the mean over samples divided by T x D.
            let (_, t, d) = e.dims3()?;
            let norm2 = e.sqr()?.sum_keepdim(D::Minus1)?.sum_keepdim(1)?;
            let per = ((norm2 + c * c)?.sqrt()? - c)?;
            per.broadcast_as(e.shape())? / (t * d) as f64
        }
    }
}

/// Log-normal training sigmas: exp(p_mean + p_std z).
pub fn lognormal_sigmas(rng: &mut StdRng, edm: &Edm, n: usize) -> Vec<f64> {
    (0..n)
        .map(|_| (edm.p_mean + edm.p_std * rng.sample::<f64, _>(StandardNormal)).exp())
        .collect()
}

fn weighted_mean(elementwise: &Tensor, weights: &[f64]) -> Result<Tensor> {
    elementwise
        .broadcast_mul(&per_sample(weights, elementwise.device())?)?
        .mean_all()
}

/// The prefix of a training batch: each chunk's first 0..=`rows` rows, drawn per sample (none where
/// `rows` is 0, drawing nothing, so an unconditioned run's randomness is what it always was).
fn training_prefix(rng: &mut StdRng, x0: &Tensor, rows: usize) -> Result<Option<Prefix>> {
    if rows == 0 {
        return Ok(None);
    }
    let lengths = crate::prefix::draw_lengths(rng, x0.dim(0)?, rows);
    Prefix::leading(x0, &lengths).map(Some)
}

/// EDM teacher loss: mean of lambda(sigma) d(D(x0 + sigma eps, sigma) - x0), each chunk given its first
/// 0..=`prefix_rows` rows (none where 0; the given rows have no error).
#[allow(clippy::too_many_arguments)]
pub fn teacher_loss(
    unet: &ConditionalUnet1D,
    edm: &Edm,
    x0: &Tensor,
    obs: &Tensor,
    distance_kind: Distance,
    c: f64,
    prefix_rows: usize,
    rng: &mut StdRng,
) -> Result<Tensor> {
    let b = x0.dim(0)?;
    let sigmas = lognormal_sigmas(rng, edm, b);
    let noise = rng::randn(rng, x0.shape(), x0.device())?;
    let x = (x0 + noise.broadcast_mul(&per_sample(&sigmas, x0.device())?)?)?;
    let prefix = training_prefix(rng, x0, prefix_rows)?;
    let pred = teacher_denoise(
        unet,
        edm,
        &x,
        &sigmas,
        obs,
        prefix.as_ref(),
        &mut Mode::Train(rng),
    )?;
    let weights: Vec<f64> = sigmas.iter().map(|&s| edm.loss_weight(s)).collect();
    weighted_mean(&distance(&(pred - x0)?, distance_kind, c)?, &weights)
}

/// DDPM epsilon-prediction MSE with k ~ U{0..K-1}.
pub fn ddpm_loss(
    unet: &ConditionalUnet1D,
    sched: &DdpmSchedule,
    x0: &Tensor,
    obs: &Tensor,
    rng: &mut StdRng,
) -> Result<Tensor> {
    let b = x0.dim(0)?;
    let dev = x0.device();
    let ks: Vec<usize> = (0..b)
        .map(|_| rng.random_range(0..sched.train_steps()))
        .collect();
    let ab: Vec<f64> = ks.iter().map(|&k| sched.alphas_cumprod[k]).collect();
    let noise = rng::randn(rng, x0.shape(), dev)?;
    let x = (x0.broadcast_mul(&per_sample(
        &ab.iter().map(|a| a.sqrt()).collect::<Vec<_>>(),
        dev,
    )?)? + noise.broadcast_mul(&per_sample(
        &ab.iter().map(|a| (1.0 - a).sqrt()).collect::<Vec<_>>(),
        dev,
    )?)?)?;
    let steps = Tensor::from_vec(ks.iter().map(|&k| k as f32).collect::<Vec<_>>(), b, dev)?;
    let eps = unet.forward(&x, &steps, None, obs, &mut Mode::Train(rng))?;
    (eps - noise)?.sqr()?.mean_all()
}

/// Noise levels of the DSM term: half Karras positions U[0, position_max] over the noisy part of the schedule,
/// half log-normal, the log-normal ones raised to sigma_min. The term jumps each sample to sigma_min, and
/// from below sigma_min that jump runs backwards: G = (s/t) x + (1 - s/t) g puts weight s/t > 1 on the noisy
/// input (4x at sigma = 0.005), while lambda(sigma) ~ 1/sigma^2 (40000x there). The 1.2 % of log-normal draws
/// below 0.02 taught a jump inference never makes, and the deep ones gave single-step losses near 30 against
/// 0.03 (step 1916 of a seed-2 run), a gradient that also inflates AdamW's second moment for thousands of
/// steps. At sigma_min itself the jump is the identity, so a raised draw adds no gradient.
fn dsm_sigmas(rng: &mut StdRng, edm: &Edm, b: usize, position_max: f64) -> Vec<f64> {
    let first = b.div_ceil(2);
    let mut sigmas: Vec<f64> = (0..first)
        .map(|_| edm.karras_position(rng.random_range(0.0..position_max)))
        .collect();
    sigmas.extend(
        lognormal_sigmas(rng, edm, b - first)
            .into_iter()
            .map(|s| s.max(edm.sigma_min)),
    );
    sigmas
}

/// Settings of the distillation loss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CtmLossConfig {
    pub objective: Objective,
    pub distance: Distance,
    /// Weight alpha of the consistency term.
    pub ctm_weight: f64,
    /// Weight beta of the DSM auxiliary term.
    pub dsm_weight: f64,
    /// Karras positions of the first half of the DSM sigmas: U[0, dsm_position_max].
    pub dsm_position_max: f64,
}

impl Default for CtmLossConfig {
    fn default() -> Self {
        Self {
            objective: Objective::CtmLocal,
            distance: Distance::ElementwiseSquaredHuber,
            ctm_weight: 1.0,
            dsm_weight: 1.0,
            dsm_position_max: 0.7,
        }
    }
}

/// The networks of one distillation step. `student` carries trainable variables; `target` (phi) and
/// `teacher` must be built from plain tensors, so no gradient reaches their weights.
pub struct Distillation<'a> {
    pub student: &'a ConditionalUnet1D,
    pub target: &'a ConditionalUnet1D,
    pub teacher: &'a ConditionalUnet1D,
    pub edm: Edm,
    /// Each chunk is given its first 0..=prefix_rows rows, the same in every network (0: none).
    pub prefix_rows: usize,
}

/// Both terms of the distillation loss and their weighted sum.
pub struct CtmLoss {
    pub total: Tensor,
    pub ctm: Tensor,
    pub dsm: Tensor,
}

impl Distillation<'_> {
    /// One Heun step of the teacher's probability-flow ODE from t to u per sample (no clamp).
    fn teacher_step(
        &self,
        x: &Tensor,
        t: &[f64],
        u: &[f64],
        obs: &Tensor,
        prefix: Option<&Prefix>,
    ) -> Result<Tensor> {
        crate::sampler::heun_step(x, t, u, |x, sigma| {
            teacher_denoise(
                self.teacher,
                &self.edm,
                x,
                sigma,
                obs,
                prefix,
                &mut Mode::Eval,
            )
        })
    }

    pub fn loss(
        &self,
        x0: &Tensor,
        obs: &Tensor,
        cfg: &CtmLossConfig,
        rng: &mut StdRng,
    ) -> Result<CtmLoss> {
        let (b, horizon, dim) = x0.dims3()?;
        let c = crate::schedule::karras::huber_c(horizon, dim);
        let dev = x0.device();
        let edm = &self.edm;
        let sigma_min = vec![edm.sigma_min; b];

        // CTM term
        let idx: Vec<CtmIndices> = (0..b)
            .map(|_| CtmIndices::draw(rng, edm.bins, cfg.objective))
            .collect();
        let (t, u, s): (Vec<f64>, Vec<f64>, Vec<f64>) = {
            let sig: Vec<_> = idx.iter().map(|i| i.sigmas(edm)).collect();
            (
                sig.iter().map(|v| v.0).collect(),
                sig.iter().map(|v| v.1).collect(),
                sig.iter().map(|v| v.2).collect(),
            )
        };
        let noise = rng::randn(rng, x0.shape(), dev)?;
        let prefix = training_prefix(rng, x0, self.prefix_rows)?;
        let p = prefix.as_ref();
        // The given rows are clean at every noise level: the teacher's step starts from them.
        let x_t = (x0 + noise.broadcast_mul(&per_sample(&t, dev)?)?)?;
        let x_t = Prefix::impose_if(p, x_t)?;
        let x_u = self.teacher_step(&x_t, &t, &u, obs, p)?.detach();

        let jumped = student_jump(
            self.student,
            edm,
            &x_t,
            &t,
            &s,
            obs,
            p,
            &mut Mode::Train(rng),
        )?;
        // phi's weights are constants, but the student's output flows through its input.
        let pred = student_jump(
            self.target,
            edm,
            &jumped,
            &s,
            &sigma_min,
            obs,
            p,
            &mut Mode::Train(rng),
        )?;
        let target = {
            let mid = student_jump(
                self.target,
                edm,
                &x_u,
                &u,
                &s,
                obs,
                p,
                &mut Mode::Train(rng),
            )?;
            student_jump(
                self.target,
                edm,
                &mid,
                &s,
                &sigma_min,
                obs,
                p,
                &mut Mode::Train(rng),
            )?
            .detach()
        };
        let ctm = distance(&(pred - target)?, cfg.distance, c)?.mean_all()?;

        let sigmas = dsm_sigmas(rng, edm, b, cfg.dsm_position_max);
        let noise = rng::randn(rng, x0.shape(), dev)?;
        let x_sigma = (x0 + noise.broadcast_mul(&per_sample(&sigmas, dev)?)?)?;
        let pred = student_jump(
            self.student,
            edm,
            &x_sigma,
            &sigmas,
            &sigma_min,
            obs,
            p,
            &mut Mode::Train(rng),
        )?;
        let weights: Vec<f64> = sigmas.iter().map(|&s| edm.loss_weight(s)).collect();
        let dsm = weighted_mean(&distance(&(pred - x0)?, cfg.distance, c)?, &weights)?;

        let total = ((&ctm * cfg.ctm_weight)? + (&dsm * cfg.dsm_weight)?)?;
        Ok(CtmLoss { total, ctm, dsm })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dsm_sigmas_stay_at_or_above_sigma_min_and_keep_the_log_normal_half() {
        let edm = Edm::default();
        let mut rng = crate::rng::seeded(7);
        let (mut raised, mut below_one) = (0, 0);
        for _ in 0..2000 {
            let sigmas = dsm_sigmas(&mut rng, &edm, 16, 0.7);
            assert_eq!(sigmas.len(), 16);
            assert!(sigmas.iter().all(|&s| s >= edm.sigma_min), "{sigmas:?}");
            // The Karras half stays on the noisy part of the mesh.
            let floor = edm.karras_position(0.7);
            assert!(sigmas[..8].iter().all(|&s| s >= floor), "{sigmas:?}");
            raised += sigmas[8..].iter().filter(|&&s| s == edm.sigma_min).count();
            below_one += sigmas[8..].iter().filter(|&&s| s < 1.0).count();
        }
        // About 1.2 % of 16000 log-normal draws fall below sigma_min; most are under 1.
        assert!((100..300).contains(&raised), "{raised} raised");
        assert!(below_one > 12000, "{below_one} below 1");
    }
}
