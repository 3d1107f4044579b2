//! The two-mode action distribution the learning tests train on: chunks that hold one of two points, an
//! observation context that names the mode or leaves it open, and the teacher and student set-ups.

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use policy::loss::{teacher_loss, CtmLossConfig, Distillation};
use policy::nn::init::SeededVarMap;
use policy::nn::store::{frozen_builder, frozen_tensors};
use policy::nn::{ConditionalUnet1D, UnetConfig};
use policy::rng;
use policy::sampler::{InitialNoise, SampleConfig};
use policy::schedule::karras::{huber_c, Distance, Edm};
use policy::train::{run_training, OptimConfig, RunConfig, TrainReport};
use policy::warm_start::student_from_teacher;
use rand::Rng;

pub const DEV: Device = Device::Cpu;
pub const HORIZON: usize = 4;
pub const DIM: usize = 2;
pub const MODES: [[f32; 2]; 2] = [[0.6, 0.3], [-0.5, -0.4]];

pub fn config(s_conditioning: bool) -> UnetConfig {
    UnetConfig {
        input_dim: DIM,
        obs_dim: 2,
        down_dims: vec![32, 64],
        kernel_size: 3,
        n_groups: 8,
        step_embed_dim: 32,
        s_conditioning,
        prefix_conditioning: false,
        dropout_down_up: if s_conditioning { 0.1 } else { 0.0 },
        dropout_mid: if s_conditioning { 0.1 } else { 0.0 },
    }
}

/// Observation contexts: one that names mode A, one that names mode B, and an ambiguous one where both modes
/// are equally likely.
pub const CONTEXTS: [[f32; 2]; 3] = [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]];

/// Chunks that hold one mode's point over the whole horizon, with a little noise, for the given contexts.
pub fn data_for(rng: &mut rand::rngs::StdRng, contexts: &[usize]) -> (Tensor, Tensor) {
    let mut v = Vec::with_capacity(contexts.len() * HORIZON * DIM);
    let mut o = Vec::with_capacity(contexts.len() * 2);
    for &c in contexts {
        let mode = if c < 2 { c } else { rng.random_range(0..2) };
        let m = MODES[mode];
        for _ in 0..HORIZON {
            for value in m {
                v.push(value + rng.random_range(-0.05f32..0.05));
            }
        }
        o.extend_from_slice(&CONTEXTS[c]);
    }
    let b = contexts.len();
    (
        Tensor::from_vec(v, (b, HORIZON, DIM), &DEV).unwrap(),
        Tensor::from_vec(o, (b, 2), &DEV).unwrap(),
    )
}

/// A training batch over all three contexts.
pub fn batch(rng: &mut rand::rngs::StdRng, b: usize) -> (Tensor, Tensor) {
    let contexts: Vec<usize> = (0..b).map(|_| rng.random_range(0..3)).collect();
    data_for(rng, &contexts)
}

/// Each chunk's mean point.
pub fn points(chunks: &Tensor) -> Vec<[f64; 2]> {
    let m: Vec<Vec<f32>> = chunks.mean(1).unwrap().to_vec2().unwrap();
    m.into_iter().map(|p| [p[0] as f64, p[1] as f64]).collect()
}

/// Squared MMD with a Gaussian kernel (biased estimator).
pub fn mmd2(a: &[[f64; 2]], b: &[[f64; 2]], bandwidth: f64) -> f64 {
    let k = |x: &[f64; 2], y: &[f64; 2]| {
        (-((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2)) / (2.0 * bandwidth * bandwidth)).exp()
    };
    let mean = |p: &[[f64; 2]], q: &[[f64; 2]]| {
        p.iter()
            .map(|x| q.iter().map(|y| k(x, y)).sum::<f64>())
            .sum::<f64>()
            / (p.len() * q.len()) as f64
    };
    mean(a, a) + mean(b, b) - 2.0 * mean(a, b)
}

pub fn centroid(p: &[[f64; 2]]) -> [f64; 2] {
    let n = p.len() as f64;
    [
        p.iter().map(|x| x[0]).sum::<f64>() / n,
        p.iter().map(|x| x[1]).sum::<f64>() / n,
    ]
}

pub fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Fraction of points nearest each mode, and of points within 0.2 of one.
pub fn mode_shares(p: &[[f64; 2]]) -> ([f64; 2], f64) {
    let mut counts = [0usize; 2];
    let mut near = 0;
    for x in p {
        let d: Vec<f64> = MODES
            .iter()
            .map(|m| ((x[0] - m[0] as f64).powi(2) + (x[1] - m[1] as f64).powi(2)).sqrt())
            .collect();
        let i = if d[0] < d[1] { 0 } else { 1 };
        counts[i] += 1;
        near += (d[i] < 0.2) as usize;
    }
    let n = p.len() as f64;
    (
        [counts[0] as f64 / n, counts[1] as f64 / n],
        near as f64 / n,
    )
}

pub fn sample_cfg(initial: InitialNoise) -> SampleConfig {
    SampleConfig {
        horizon: HORIZON,
        action_dim: DIM,
        initial,
        chaining: Default::default(),
        heun_bins: Some(40),
        ddim_steps: 15,
    }
}

pub struct Teacher {
    pub vars: VarMap,
    pub net: ConditionalUnet1D,
}

pub fn run(steps: usize, seed: u64, lr: f64, warmup_steps: usize) -> RunConfig {
    RunConfig {
        steps,
        seed,
        optim: OptimConfig {
            lr,
            warmup_steps,
            ..Default::default()
        },
        ema: None,
        validate_every: 0,
        stop_after: None,
    }
}

pub fn train_teacher(steps: usize, seed: u64) -> Teacher {
    train_teacher_given(steps, seed, 0)
}

/// The teacher, each training chunk given its first 0..=`prefix_rows` rows (an unconditioned one for 0).
pub fn train_teacher_given(steps: usize, seed: u64, prefix_rows: usize) -> Teacher {
    let vars = VarMap::new();
    let unet = UnetConfig {
        prefix_conditioning: prefix_rows > 0,
        ..config(false)
    };
    let net = ConditionalUnet1D::new(&unet, SeededVarMap::builder(&vars, seed, DType::F32, &DEV))
        .unwrap();
    let c = huber_c(HORIZON, DIM);
    let bar = indicatif::ProgressBar::hidden();
    let loss = |_: usize, r: &mut rand::rngs::StdRng| {
        let (x0, obs) = batch(r, 64);
        teacher_loss(
            &net,
            &Edm::default(),
            &x0,
            &obs,
            Distance::ElementwiseSquaredHuber,
            c,
            prefix_rows,
            r,
        )
    };
    run_training(&vars, &run(steps, seed + 1, 2e-3, 50), &bar, loss, || {
        Ok(None)
    })
    .unwrap();
    Teacher { vars, net }
}

/// Observation features of `n` samples in one context.
pub fn context_obs(context: usize, n: usize) -> Tensor {
    data_for(&mut rng::seeded(0), &vec![context; n]).1
}

/// The consistency student distilled from `teacher` for `steps` on `edm`'s mesh: frozen teacher, student
/// warm-started from it, target = stop-gradient copy (decay 0), every chunk given its first
/// 0..=`prefix_rows` rows (the teacher must have been trained with them).
pub fn distill_student(
    teacher: &Teacher,
    edm: Edm,
    prefix_rows: usize,
    steps: usize,
) -> (ConditionalUnet1D, TrainReport) {
    let unet = |s: bool| UnetConfig {
        prefix_conditioning: prefix_rows > 0,
        ..config(s)
    };
    let frozen_teacher = ConditionalUnet1D::new(
        &unet(false),
        frozen_builder(frozen_tensors(&teacher.vars), DType::F32, &DEV),
    )
    .unwrap();
    let student_vars = VarMap::new();
    for (name, t) in student_from_teacher(&frozen_tensors(&teacher.vars), 32).unwrap() {
        student_vars
            .data()
            .lock()
            .unwrap()
            .insert(name, Var::from_tensor(&t).unwrap());
    }
    let student = ConditionalUnet1D::new(
        &unet(true),
        SeededVarMap::builder(&student_vars, 0, DType::F32, &DEV),
    )
    .unwrap();
    let bar = indicatif::ProgressBar::hidden();
    let loss = |_: usize, r: &mut rand::rngs::StdRng| {
        let target = ConditionalUnet1D::new(
            &unet(true),
            frozen_builder(frozen_tensors(&student_vars), DType::F32, &DEV),
        )?;
        let distill = Distillation {
            student: &student,
            target: &target,
            teacher: &frozen_teacher,
            edm,
            prefix_rows,
        };
        let (x0, obs) = batch(r, 64);
        Ok(distill.loss(&x0, &obs, &CtmLossConfig::default(), r)?.total)
    };
    let (report, _) = run_training(&student_vars, &run(steps, 17, 5e-4, 20), &bar, loss, || {
        Ok(None)
    })
    .unwrap();
    (student, report)
}
