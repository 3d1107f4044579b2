//! Learning on generated data: a two-mode action distribution. The EDM teacher must reproduce it (both modes,
//! small MMD), and the distilled consistency student must match the teacher in 1 and 3 steps.

use std::time::Instant;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use policy::loss::{teacher_loss, CtmLossConfig, Distillation};
use policy::nn::init::SeededVarMap;
use policy::nn::store::{frozen_builder, frozen_tensors};
use policy::nn::{ConditionalUnet1D, UnetConfig};
use policy::rng;
use policy::sampler::{sample_consistency, sample_heun, SampleConfig};
use policy::schedule::karras::{huber_c, Distance, Edm};
use policy::train::{step, OptimConfig};
use policy::warm_start::student_from_teacher;
use rand::Rng;

const DEV: Device = Device::Cpu;
const HORIZON: usize = 4;
const DIM: usize = 2;
const MODES: [[f32; 2]; 2] = [[0.6, 0.3], [-0.5, -0.4]];

fn config(s_conditioning: bool) -> UnetConfig {
    UnetConfig {
        input_dim: DIM,
        obs_dim: 2,
        down_dims: vec![32, 64],
        kernel_size: 3,
        n_groups: 8,
        step_embed_dim: 32,
        s_conditioning,
        dropout_down_up: if s_conditioning { 0.1 } else { 0.0 },
        dropout_mid: if s_conditioning { 0.1 } else { 0.0 },
    }
}

/// Chunks that hold one mode's point over the whole horizon, with a little noise.
fn data(rng: &mut rand::rngs::StdRng, b: usize) -> Tensor {
    let mut v = Vec::with_capacity(b * HORIZON * DIM);
    for _ in 0..b {
        let m = MODES[rng.random_range(0..2)];
        for _ in 0..HORIZON {
            for d in 0..DIM {
                v.push(m[d] + rng.random_range(-0.05f32..0.05));
            }
        }
    }
    Tensor::from_vec(v, (b, HORIZON, DIM), &DEV).unwrap()
}

/// Each chunk's mean point.
fn points(chunks: &Tensor) -> Vec<[f64; 2]> {
    let m: Vec<Vec<f32>> = chunks.mean(1).unwrap().to_vec2().unwrap();
    m.into_iter().map(|p| [p[0] as f64, p[1] as f64]).collect()
}

/// Squared MMD with a Gaussian kernel (biased estimator).
fn mmd2(a: &[[f64; 2]], b: &[[f64; 2]], bandwidth: f64) -> f64 {
    let k = |x: &[f64; 2], y: &[f64; 2]| {
        (-((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2)) / (2.0 * bandwidth * bandwidth)).exp()
    };
    let mean = |p: &[[f64; 2]], q: &[[f64; 2]]| {
        p.iter().map(|x| q.iter().map(|y| k(x, y)).sum::<f64>()).sum::<f64>() / (p.len() * q.len()) as f64
    };
    mean(a, a) + mean(b, b) - 2.0 * mean(a, b)
}

/// Fraction of points nearest each mode, and of points within 0.2 of one.
fn mode_shares(p: &[[f64; 2]]) -> ([f64; 2], f64) {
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
    ([counts[0] as f64 / n, counts[1] as f64 / n], near as f64 / n)
}

fn sample_cfg() -> SampleConfig {
    SampleConfig {
        horizon: HORIZON,
        action_dim: DIM,
        // An unconditional two-mode distribution needs the full initial variance: from N(0, I) at sigma 80
        // every ODE trajectory starts at nearly the same point and lands on the same mode. (The reduced
        // variance default relies on observations making the conditional distribution narrow.)
        initial: policy::sampler::InitialNoise::SigmaMax,
        chaining: Default::default(),
        heun_bins: Some(40),
        ddim_steps: 15,
    }
}

struct Teacher {
    vars: VarMap,
    net: ConditionalUnet1D,
}

fn train_teacher(steps: usize, seed: u64) -> Teacher {
    let vars = VarMap::new();
    let net = ConditionalUnet1D::new(&config(false), SeededVarMap::builder(&vars, seed, DType::F32, &DEV)).unwrap();
    let cfg = OptimConfig { lr: 2e-3, warmup_steps: 50, ..Default::default() };
    let mut opt = cfg.adamw(&vars).unwrap();
    let mut r = rng::seeded(seed + 1);
    let obs = Tensor::zeros((64, 2), DType::F32, &DEV).unwrap();
    let c = huber_c(HORIZON, DIM);
    for k in 0..steps {
        let x0 = data(&mut r, 64);
        let loss = teacher_loss(&net, &Edm::default(), &x0, &obs, Distance::ElementwiseSquaredHuber, c, &mut r).unwrap();
        step(&mut opt, &cfg, k, steps, &loss).unwrap();
    }
    Teacher { vars, net }
}

#[test]
fn teacher_learns_both_modes_and_the_student_matches_it() {
    let t0 = Instant::now();
    let teacher = train_teacher(800, 3);
    let edm = Edm::default();
    let n = 256;
    let obs = Tensor::zeros((n, 2), DType::F32, &DEV).unwrap();
    let reference = points(&data(&mut rng::seeded(99), n));
    let heun = points(&sample_heun(&teacher.net, &edm, &obs, &sample_cfg(), &mut rng::seeded(5)).unwrap());
    let (shares, near) = mode_shares(&heun);
    let teacher_mmd = mmd2(&heun, &reference, 0.1);
    eprintln!("teacher: {:.1}s, shares {shares:?}, near {near:.2}, mmd2 {teacher_mmd:.4}", t0.elapsed().as_secs_f64());
    assert!(shares.iter().all(|s| (0.3..=0.7).contains(s)), "both modes: {shares:?}");
    assert!(near > 0.9, "samples sit on the modes: {near}");
    assert!(teacher_mmd < 0.02, "teacher MMD^2 {teacher_mmd}");

    // Distil: frozen teacher, student warm-started from it, target = stop-gradient copy (decay 0).
    let t1 = Instant::now();
    let frozen_teacher =
        ConditionalUnet1D::new(&config(false), frozen_builder(frozen_tensors(&teacher.vars), DType::F32, &DEV)).unwrap();
    let student_vars = VarMap::new();
    for (name, t) in student_from_teacher(&frozen_tensors(&teacher.vars), 32).unwrap() {
        student_vars.data().lock().unwrap().insert(name, Var::from_tensor(&t).unwrap());
    }
    let student =
        ConditionalUnet1D::new(&config(true), SeededVarMap::builder(&student_vars, 0, DType::F32, &DEV)).unwrap();
    let cfg = OptimConfig { lr: 5e-4, warmup_steps: 20, ..Default::default() };
    let mut opt = cfg.adamw(&student_vars).unwrap();
    let mut r = rng::seeded(17);
    let train_obs = Tensor::zeros((64, 2), DType::F32, &DEV).unwrap();
    let steps = 400;
    for k in 0..steps {
        let target = ConditionalUnet1D::new(&config(true), frozen_builder(frozen_tensors(&student_vars), DType::F32, &DEV))
            .unwrap();
        let distill = Distillation { student: &student, target: &target, teacher: &frozen_teacher, edm };
        let loss = distill.loss(&data(&mut r, 64), &train_obs, &CtmLossConfig::default(), &mut r).unwrap();
        step(&mut opt, &cfg, k, steps, &loss.total).unwrap();
    }
    for steps in [1, 3] {
        let cp = points(&sample_consistency(&student, &edm, &obs, &sample_cfg(), steps, &mut rng::seeded(6)).unwrap());
        let (shares, near) = mode_shares(&cp);
        let to_teacher = mmd2(&cp, &heun, 0.1);
        eprintln!("cp{steps}: {:.1}s, shares {shares:?}, near {near:.2}, mmd2 to teacher {to_teacher:.4}", t1.elapsed().as_secs_f64());
        assert!(shares.iter().all(|s| (0.3..=0.7).contains(s)), "cp{steps} keeps both modes: {shares:?}");
        assert!(to_teacher < 0.03, "cp{steps} MMD^2 to the teacher {to_teacher}");
    }
}
