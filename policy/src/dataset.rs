//! Demonstrations for training: a LeRobot v3 dataset (`dataset::Dataset`) held in memory as raw bytes and
//! floats, cut into Diffusion Policy's windows (`dataset::windows`, docs/spec/policy.md 6.4) and served as normalised
//! batches. Images stay uint8 until a batch is built (100 episodes of two 84x84 cameras fit in ~400 MB).

use std::path::Path;

use anyhow::{bail, Context, Result};
use candle_core::{Device, Tensor};
use dataset::windows::WindowSpec;
use rand::rngs::StdRng;
use rand::Rng;

use crate::base_frame::BaseFrame;
use crate::checkpoint::Normalizers;
use crate::config::PolicyConfig;
use crate::nn::vision::images_to_input;
use crate::normalizer::Normalizer;

/// One episode: rows of state and action, and per camera the frames' RGB bytes back to back.
struct Episode {
    len: usize,
    states: Vec<f32>,
    actions: Vec<f32>,
    images: Vec<Vec<u8>>,
}

pub struct DemoData {
    episodes: Vec<Episode>,
    /// Dataset episode index of each held episode.
    indices: Vec<usize>,
    /// Dataset camera slot of each config camera.
    cameras: Vec<usize>,
    image_size: usize,
    state_dim: usize,
    action_dim: usize,
    /// The frame batches carry the base's poses in (the config's).
    frame: BaseFrame,
}

/// One training batch, normalised: `images[frame][camera]` (B, 3, H, W) in [-1, 1], `states[frame]`
/// (B, state_dim), `actions` (B, horizon, action_dim).
pub struct Batch {
    pub images: Vec<Vec<Tensor>>,
    pub states: Vec<Tensor>,
    pub actions: Tensor,
}

impl DemoData {
    /// Loads every episode of the dataset at `root` that `config` can train on (its cameras, image size and
    /// dimensions must match the dataset's).
    pub fn load(root: &Path, config: &PolicyConfig, bar: &indicatif::ProgressBar) -> Result<Self> {
        let dataset = dataset::Dataset::open(root)?;
        let obs = &config.observation;
        if obs.state_dim != bus::layout::STATE_DIM || config.action_dim != bus::layout::ACTION_DIM {
            bail!(
                "the policy config has state/action dims {}/{}, the dataset layout {}/{}",
                obs.state_dim,
                config.action_dim,
                bus::layout::STATE_DIM,
                bus::layout::ACTION_DIM
            );
        }
        let (w, h) = dataset.info().image_size()?;
        if w as usize != obs.image_size || h as usize != obs.image_size {
            bail!(
                "{}: images are {w}x{h}, the policy config expects {s}x{s}",
                root.display(),
                s = obs.image_size
            );
        }
        let cameras = obs
            .cameras
            .iter()
            .map(|c| dataset::layout::camera_slot(c))
            .collect::<Result<Vec<_>>>()?;
        if dataset.episodes().is_empty() {
            bail!("{}: the dataset has no episodes", root.display());
        }
        bar.set_length(dataset.episodes().len() as u64);
        let frame_bytes = obs.image_size * obs.image_size * 3;
        let mut episodes = Vec::new();
        for i in 0..dataset.episodes().len() {
            let frames = dataset.load_episode(i)?;
            let mut ep = Episode {
                len: frames.len(),
                states: Vec::with_capacity(frames.len() * obs.state_dim),
                actions: Vec::with_capacity(frames.len() * config.action_dim),
                images: vec![Vec::with_capacity(frames.len() * frame_bytes); cameras.len()],
            };
            for (k, f) in frames.iter().enumerate() {
                if f.state.len() != obs.state_dim || f.action.len() != config.action_dim {
                    bail!(
                        "episode {i} frame {k}: state {} / action {} values, the config expects {} / {}",
                        f.state.len(),
                        f.action.len(),
                        obs.state_dim,
                        config.action_dim
                    );
                }
                if let Some(v) = f.state.iter().chain(&f.action).find(|v| !v.is_finite()) {
                    bail!("episode {i} frame {k}: non-finite value {v}");
                }
                ep.states.extend_from_slice(&f.state);
                ep.actions.extend_from_slice(&f.action);
                for (slot, &cam) in cameras.iter().enumerate() {
                    let img = f.images[cam]
                        .decode()
                        .with_context(|| format!("episode {i} frame {k} camera {cam}"))?;
                    if img.rgb.len() != frame_bytes {
                        bail!(
                            "episode {i} frame {k}: image is {}x{}",
                            img.width,
                            img.height
                        );
                    }
                    ep.images[slot].extend_from_slice(&img.rgb);
                }
            }
            episodes.push(ep);
            bar.inc(1);
        }
        Ok(Self {
            indices: (0..episodes.len()).collect(),
            episodes,
            cameras,
            image_size: obs.image_size,
            state_dim: obs.state_dim,
            action_dim: config.action_dim,
            frame: config.base_frame,
        })
    }

    pub fn num_episodes(&self) -> usize {
        self.episodes.len()
    }

    pub fn num_frames(&self) -> usize {
        self.episodes.iter().map(|e| e.len).sum()
    }

    /// Dataset episode indices held here.
    pub fn episode_indices(&self) -> &[usize] {
        &self.indices
    }

    /// Splits off every `every`-th episode (1st, (every+1)-th, ...) for validation; `every` 0 keeps all for
    /// training. Deterministic, so the same dataset always validates on the same episodes.
    pub fn split_validation(self, every: usize) -> (DemoData, Option<DemoData>) {
        if every == 0 || self.episodes.len() < 2 {
            return (self, None);
        }
        let (mut train, mut val) = (self.empty_like(), self.empty_like());
        for (k, (ep, idx)) in self.episodes.into_iter().zip(self.indices).enumerate() {
            let part = if k % every == 0 { &mut val } else { &mut train };
            part.episodes.push(ep);
            part.indices.push(idx);
        }
        (train, Some(val))
    }

    fn empty_like(&self) -> DemoData {
        DemoData {
            episodes: Vec::new(),
            indices: Vec::new(),
            cameras: self.cameras.clone(),
            image_size: self.image_size,
            state_dim: self.state_dim,
            action_dim: self.action_dim,
            frame: self.frame,
        }
    }

    /// Min-max normalisers of state and action (docs/spec/policy.md 6.3): over every frame held, or, where the
    /// network sees the base in its own frame (`base_frame`), over every window of `spec` as the network
    /// sees it.
    pub fn fit_normalizers(&self, spec: &WindowSpec) -> Result<Normalizers> {
        let (mut states, mut actions) = (Vec::new(), Vec::new());
        let as_rows = |flat: &[f32], dim: usize, out: &mut Vec<Vec<f64>>| {
            out.extend(
                flat.chunks(dim)
                    .map(|r| r.iter().map(|&v| v as f64).collect()),
            )
        };
        match self.frame {
            BaseFrame::Odom => {
                for e in &self.episodes {
                    as_rows(&e.states, self.state_dim, &mut states);
                    as_rows(&e.actions, self.action_dim, &mut actions);
                }
            }
            BaseFrame::Robot => {
                for (e, start) in self.windows(spec) {
                    let idx = spec.frames(start, self.episodes[e].len);
                    let (s, a) = self.window_rows(e, &idx, spec.n_obs);
                    as_rows(&s, self.state_dim, &mut states);
                    as_rows(&a, self.action_dim, &mut actions);
                }
            }
        }
        Ok(Normalizers {
            state: Normalizer::fit(&bus::layout::STATE_NAMES, &states)?,
            action: Normalizer::fit(&bus::layout::ACTION_NAMES, &actions)?,
        })
    }

    /// One window's raw rows as the network sees them: the states of its `n_obs` observation frames and the
    /// actions of all its frames, flat, with the base's poses in the data's frame (the newest observation's
    /// base pose the reference).
    fn window_rows(&self, e: usize, idx: &[usize], n_obs: usize) -> (Vec<f32>, Vec<f32>) {
        let frame = self.frame;
        let ep = &self.episodes[e];
        let (sd, ad) = (self.state_dim, self.action_dim);
        let reference = frame.reference(&ep.states[idx[n_obs - 1] * sd..]);
        let mut states = Vec::with_capacity(n_obs * sd);
        for &k in &idx[..n_obs] {
            states.extend_from_slice(&ep.states[k * sd..(k + 1) * sd]);
            let at = states.len() - sd;
            frame.to_network(reference, &mut states[at..]);
        }
        let mut actions = Vec::with_capacity(idx.len() * ad);
        for &k in idx {
            actions.extend_from_slice(&ep.actions[k * ad..(k + 1) * ad]);
            let at = actions.len() - ad;
            frame.to_network(reference, &mut actions[at..]);
        }
        (states, actions)
    }

    /// Every (episode, start) window of the spec.
    pub fn windows(&self, spec: &WindowSpec) -> Vec<(usize, i64)> {
        self.episodes
            .iter()
            .enumerate()
            .flat_map(|(e, ep)| spec.starts(ep.len).map(move |s| (e, s)))
            .collect()
    }

    /// The batch of the given windows.
    pub fn batch(
        &self,
        spec: &WindowSpec,
        windows: &[(usize, i64)],
        normalizers: &Normalizers,
        device: &Device,
    ) -> Result<Batch> {
        let b = windows.len();
        let frames: Vec<(usize, Vec<usize>)> = windows
            .iter()
            .map(|&(e, s)| (e, spec.frames(s, self.episodes[e].len)))
            .collect();
        let rows: Vec<(Vec<f32>, Vec<f32>)> = frames
            .iter()
            .map(|(e, idx)| self.window_rows(*e, idx, spec.n_obs))
            .collect();
        let px = self.image_size * self.image_size * 3;
        let mut images = Vec::with_capacity(spec.n_obs);
        let mut states = Vec::with_capacity(spec.n_obs);
        for f in 0..spec.n_obs {
            let mut cams = Vec::with_capacity(self.cameras.len());
            for slot in 0..self.cameras.len() {
                let mut bytes = Vec::with_capacity(b * px);
                for (e, idx) in &frames {
                    let k = idx[f];
                    bytes.extend_from_slice(&self.episodes[*e].images[slot][k * px..(k + 1) * px]);
                }
                let rgb =
                    Tensor::from_vec(bytes, (b, self.image_size, self.image_size, 3), device)?;
                cams.push(images_to_input(&rgb)?);
            }
            images.push(cams);
            let mut s = Vec::with_capacity(b * self.state_dim);
            for (window_states, _) in &rows {
                s.extend_from_slice(&window_states[f * self.state_dim..(f + 1) * self.state_dim]);
            }
            let raw = Tensor::from_vec(s, (b, self.state_dim), device)?;
            states.push(normalizers.state.normalize(&raw)?);
        }
        let a: Vec<f32> = rows.into_iter().flat_map(|(_, a)| a).collect();
        let raw = Tensor::from_vec(a, (b, spec.horizon, self.action_dim), device)?;
        Ok(Batch {
            images,
            states,
            actions: normalizers.action.normalize(&raw)?,
        })
    }

    /// `b` windows drawn uniformly with replacement.
    pub fn random_batch(
        &self,
        spec: &WindowSpec,
        windows: &[(usize, i64)],
        b: usize,
        normalizers: &Normalizers,
        rng: &mut StdRng,
        device: &Device,
    ) -> Result<Batch> {
        if windows.is_empty() {
            bail!("no training windows: every episode is shorter than the horizon allows");
        }
        let pick: Vec<(usize, i64)> = (0..b)
            .map(|_| windows[rng.random_range(0..windows.len())])
            .collect();
        self.batch(spec, &pick, normalizers, device)
    }
}

/// The window shape of a policy config.
pub fn window_spec(config: &PolicyConfig) -> WindowSpec {
    WindowSpec {
        horizon: config.horizon,
        n_obs: config.n_obs_steps,
        n_action: config.n_action_steps,
    }
}
