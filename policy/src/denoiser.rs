//! The networks as denoisers: the EDM teacher D(x, sigma) and the consistency student G(x, t, s), both with
//! the boundary preconditioning of `docs/spec/policy.md` 1.2 and 2.1.

use std::borrow::Cow;

use candle_core::{Device, Result, Tensor};

use crate::nn::{ConditionalUnet1D, Mode};
use crate::prefix::Prefix;
use crate::schedule::karras::{c_noise, Edm};

/// One value per sample, shaped (B, 1, 1) to broadcast over (B, T, D), in f32.
pub fn per_sample(values: &[f64], device: &Device) -> Result<Tensor> {
    let v: Vec<f32> = values.iter().map(|&x| x as f32).collect();
    Tensor::from_vec(v, (values.len(), 1, 1), device)
}

/// [`per_sample`] in the dtype of `like` (reduced-precision inference).
pub(crate) fn per_sample_like(values: &[f64], like: &Tensor) -> Result<Tensor> {
    per_sample(values, like.device())?.to_dtype(like.dtype())
}

/// The network's time input, (B,).
fn noise_inputs(sigmas: &[f64], device: &Device) -> Result<Tensor> {
    let v: Vec<f32> = sigmas.iter().map(|&s| c_noise(s) as f32).collect();
    Tensor::from_vec(v, sigmas.len(), device)
}

/// The prefix a network is given: `prefix` where it takes one (none given: an empty one); refused where it
/// takes none.
fn resolve<'p>(
    unet: &ConditionalUnet1D,
    prefix: Option<&'p Prefix>,
    x: &Tensor,
) -> Result<Option<Cow<'p, Prefix>>> {
    match (unet.config().prefix_conditioning, prefix) {
        (true, Some(p)) => Ok(Some(Cow::Borrowed(p))),
        (true, None) => Ok(Some(Cow::Owned(Prefix::empty(x)?))),
        (false, None) => Ok(None),
        (false, Some(_)) => {
            candle_core::bail!(
                "this network was not trained with a chunk prefix (policy train --prefix-rows)"
            )
        }
    }
}

/// c_skip(sigma) x + c_out(sigma) F(c_in(sigma) x, c_noise(sigma), [c_noise(s)]; obs): the boundary-
/// preconditioned network output shared by the teacher's D and the student's g. A prefix's rows go in
/// unscaled and come out unchanged (`crate::prefix`).
#[allow(clippy::too_many_arguments)]
fn preconditioned(
    unet: &ConditionalUnet1D,
    edm: &Edm,
    x: &Tensor,
    sigmas: &[f64],
    s: Option<&[f64]>,
    obs: &Tensor,
    prefix: Option<&Prefix>,
    mode: &mut Mode,
) -> Result<Tensor> {
    let prefix = resolve(unet, prefix, x)?;
    let sc: Vec<_> = sigmas.iter().map(|&v| edm.scalings(v)).collect();
    let coef = |f: fn(&crate::schedule::karras::Scalings) -> f64| {
        per_sample_like(&sc.iter().map(f).collect::<Vec<_>>(), x)
    };
    let (c_in, c_skip, c_out) = (coef(|s| s.c_in)?, coef(|s| s.c_skip)?, coef(|s| s.c_out)?);
    let s_in = s.map(|s| noise_inputs(s, x.device())).transpose()?;
    let scaled = x.broadcast_mul(&c_in)?;
    let input = match &prefix {
        Some(p) => p.network_input(&scaled)?,
        None => scaled,
    };
    let f = unet.forward(
        &input,
        &noise_inputs(sigmas, x.device())?,
        s_in.as_ref(),
        obs,
        mode,
    )?;
    let out = (x.broadcast_mul(&c_skip)? + f.broadcast_mul(&c_out)?)?;
    Prefix::impose_if(prefix.as_deref(), out)
}

/// The EDM teacher's denoiser: D(x, sigma) = c_skip x + c_out F(c_in x, c_noise(sigma); obs), given the
/// chunk's leading rows where its network takes them.
pub fn teacher_denoise(
    unet: &ConditionalUnet1D,
    edm: &Edm,
    x: &Tensor,
    sigmas: &[f64],
    obs: &Tensor,
    prefix: Option<&Prefix>,
    mode: &mut Mode,
) -> Result<Tensor> {
    preconditioned(unet, edm, x, sigmas, None, obs, prefix, mode)
}

/// The consistency student: G(x, t, s) = (s/t) x + (1 - s/t) g(x, t, s), with
/// g = c_skip(t) x + c_out(t) F(c_in(t) x, c_noise(t), c_noise(s); obs). Requires s <= t per sample. A
/// prefix's rows come out as given.
#[allow(clippy::too_many_arguments)]
pub fn student_jump(
    unet: &ConditionalUnet1D,
    edm: &Edm,
    x: &Tensor,
    t: &[f64],
    s: &[f64],
    obs: &Tensor,
    prefix: Option<&Prefix>,
    mode: &mut Mode,
) -> Result<Tensor> {
    let g = preconditioned(unet, edm, x, t, Some(s), obs, prefix, mode)?;
    let ratio: Vec<f64> = t.iter().zip(s).map(|(t, s)| s / t).collect();
    let keep = per_sample_like(&ratio, x)?;
    let mix = per_sample_like(&ratio.iter().map(|r| 1.0 - r).collect::<Vec<_>>(), x)?;
    let jumped = (x.broadcast_mul(&keep)? + g.broadcast_mul(&mix)?)?;
    Prefix::impose_if(prefix, jumped)
}
