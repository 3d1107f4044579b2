//! Learning on generated data: a two-mode action distribution. The EDM teacher must reproduce it (both modes,
//! small MMD), and the distilled consistency student must match the teacher in 1 and 3 steps.

mod common;

use std::time::Instant;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use policy::loss::{teacher_loss, CtmLossConfig, Distillation};
use policy::nn::init::SeededVarMap;
use policy::nn::store::{frozen_builder, frozen_tensors};
use policy::nn::{ConditionalUnet1D, UnetConfig};
use policy::rng;
use policy::sampler::{sample_consistency, sample_heun, InitialNoise, SampleConfig};
use policy::schedule::karras::{huber_c, Distance, Edm};
use policy::train::{run_training, OptimConfig, RunConfig};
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

/// Observation contexts: one that names mode A, one that names mode B, and an ambiguous one where both modes
/// are equally likely.
const CONTEXTS: [[f32; 2]; 3] = [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]];

/// Chunks that hold one mode's point over the whole horizon, with a little noise, for the given contexts.
fn data_for(rng: &mut rand::rngs::StdRng, contexts: &[usize]) -> (Tensor, Tensor) {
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
fn batch(rng: &mut rand::rngs::StdRng, b: usize) -> (Tensor, Tensor) {
    let contexts: Vec<usize> = (0..b).map(|_| rng.random_range(0..3)).collect();
    data_for(rng, &contexts)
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
        p.iter()
            .map(|x| q.iter().map(|y| k(x, y)).sum::<f64>())
            .sum::<f64>()
            / (p.len() * q.len()) as f64
    };
    mean(a, a) + mean(b, b) - 2.0 * mean(a, b)
}

fn centroid(p: &[[f64; 2]]) -> [f64; 2] {
    let n = p.len() as f64;
    [
        p.iter().map(|x| x[0]).sum::<f64>() / n,
        p.iter().map(|x| x[1]).sum::<f64>() / n,
    ]
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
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
    (
        [counts[0] as f64 / n, counts[1] as f64 / n],
        near as f64 / n,
    )
}

fn sample_cfg(initial: InitialNoise) -> SampleConfig {
    SampleConfig {
        horizon: HORIZON,
        action_dim: DIM,
        initial,
        chaining: Default::default(),
        heun_bins: Some(40),
        ddim_steps: 15,
    }
}

struct Teacher {
    vars: VarMap,
    net: ConditionalUnet1D,
}

fn run(steps: usize, seed: u64, lr: f64, warmup_steps: usize) -> RunConfig {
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

fn train_teacher(steps: usize, seed: u64) -> Teacher {
    let vars = VarMap::new();
    let net = ConditionalUnet1D::new(
        &config(false),
        SeededVarMap::builder(&vars, seed, DType::F32, &DEV),
    )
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
            r,
        )
    };
    run_training(&vars, &run(steps, seed + 1, 2e-3, 50), &bar, loss, || {
        Ok(None)
    })
    .unwrap();
    Teacher { vars, net }
}

#[test]
fn the_same_seed_gives_the_same_training_run() {
    let a = train_teacher(5, 42);
    let b = train_teacher(5, 42);
    let c = train_teacher(5, 43);
    let (ta, tb, tc) = (
        frozen_tensors(&a.vars),
        frozen_tensors(&b.vars),
        frozen_tensors(&c.vars),
    );
    for (name, t) in &ta {
        assert_eq!(
            common::max_abs_diff(t, &tb[name]),
            0.0,
            "{name} differs between identical runs"
        );
    }
    assert!(ta
        .iter()
        .any(|(name, t)| common::max_abs_diff(t, &tc[name]) > 0.0));
}

fn context_obs(context: usize, n: usize) -> Tensor {
    data_for(&mut rng::seeded(0), &vec![context; n]).1
}

#[test]
fn teacher_learns_both_modes_and_the_student_matches_it() {
    let t0 = Instant::now();
    let teacher = train_teacher(600, 3);
    let edm = Edm::default();
    let n = 256;

    // Ambiguous context: both modes, in the data's proportions. An unconditional two-mode distribution needs
    // the full initial variance: from N(0, I) at sigma 80 every ODE trajectory starts at nearly the same point.
    let reference = points(&data_for(&mut rng::seeded(99), &vec![2; n]).0);
    let ambiguous = points(
        &sample_heun(
            &teacher.net,
            &edm,
            &context_obs(2, n),
            &sample_cfg(InitialNoise::SigmaMax),
            &mut rng::seeded(5),
        )
        .unwrap(),
    );
    let (shares, near) = mode_shares(&ambiguous);
    let teacher_mmd = mmd2(&ambiguous, &reference, 0.1);
    eprintln!(
        "teacher: {:.1}s, shares {shares:?}, near {near:.2}, mmd2 {teacher_mmd:.4}",
        t0.elapsed().as_secs_f64()
    );
    assert!(
        shares.iter().all(|s| (0.3..=0.7).contains(s)),
        "both modes: {shares:?}"
    );
    assert!(near > 0.9, "samples sit on the modes: {near}");
    assert!(teacher_mmd < 0.02, "teacher MMD^2 {teacher_mmd}");

    // Clear contexts, the deployed sampler settings (reduced initial variance): the named mode.
    let mut teacher_samples = Vec::new();
    for context in 0..2 {
        let pts = points(
            &sample_heun(
                &teacher.net,
                &edm,
                &context_obs(context, n),
                &sample_cfg(InitialNoise::Unit),
                &mut rng::seeded(6),
            )
            .unwrap(),
        );
        let (shares, near) = mode_shares(&pts);
        assert!(
            shares[context] > 0.95 && near > 0.9,
            "teacher context {context}: {shares:?} {near}"
        );
        teacher_samples.push(pts);
    }

    // Distil: frozen teacher, student warm-started from it, target = stop-gradient copy (decay 0).
    let t1 = Instant::now();
    // A coarser mesh for distillation: CTM-local propagates consistency one mesh step per update, so a short
    // run needs fewer steps between sigma_min and sigma_max (N is a setting, docs/spec/policy.md section 1).
    let edm = Edm { bins: 18, ..edm };
    let frozen_teacher = ConditionalUnet1D::new(
        &config(false),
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
        &config(true),
        SeededVarMap::builder(&student_vars, 0, DType::F32, &DEV),
    )
    .unwrap();
    let steps: usize = std::env::var("LEARNING_DISTILL_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let bar = indicatif::ProgressBar::hidden();
    let loss = |_: usize, r: &mut rand::rngs::StdRng| {
        let target = ConditionalUnet1D::new(
            &config(true),
            frozen_builder(frozen_tensors(&student_vars), DType::F32, &DEV),
        )?;
        let distill = Distillation {
            student: &student,
            target: &target,
            teacher: &frozen_teacher,
            edm,
        };
        let (x0, obs) = batch(r, 64);
        Ok(distill.loss(&x0, &obs, &CtmLossConfig::default(), r)?.total)
    };
    let (report, _) = run_training(&student_vars, &run(steps, 17, 5e-4, 20), &bar, loss, || {
        Ok(None)
    })
    .unwrap();
    eprintln!(
        "distillation: {steps} steps, {:.1} steps/s, mean loss {:?}",
        report.steps_per_s, report.train_losses
    );
    for steps in [1, 3] {
        for context in 0..2 {
            let obs = context_obs(context, n);
            let cp = points(
                &sample_consistency(
                    &student,
                    &edm,
                    &obs,
                    &sample_cfg(InitialNoise::Unit),
                    steps,
                    &mut rng::seeded(7),
                )
                .unwrap(),
            );
            let (shares, near) = mode_shares(&cp);
            let to_teacher = mmd2(&cp, &teacher_samples[context], 0.2);
            let offset = distance(centroid(&cp), centroid(&teacher_samples[context]));
            eprintln!(
                "cp{steps} context {context}: {:.1}s, shares {shares:?}, near {near:.2}, mmd2 to teacher {to_teacher:.4}, \
                 centroid offset {offset:.4}",
                t1.elapsed().as_secs_f64()
            );
            assert!(
                shares[context] > 0.95 && near > 0.9,
                "cp{steps} context {context}: {shares:?} {near}"
            );
            // Actions are normalised to [-1, 1]: 0.06 is 3 % of the range (the warm start alone is 0.13 off in
            // context 1 on this seed). CP-3 re-noises twice through a student distilled for only 200 steps and
            // lands farther from the teacher than CP-1 here (measured: centroid 0.066, MMD^2 0.099 in context
            // 0, against 0.003 and 0.0002 for CP-1), so its bound is looser.
            let (max_offset, max_mmd) = if steps == 1 {
                (0.06, 0.06)
            } else {
                (0.09, 0.13)
            };
            assert!(
                offset < max_offset,
                "cp{steps} context {context}: centroid {offset} from the teacher's"
            );
            assert!(
                to_teacher < max_mmd,
                "cp{steps} context {context}: MMD^2 (bandwidth 0.2) to the teacher {to_teacher}"
            );
        }
    }
}

#[test]
fn ddpm_baseline_learns_the_modes_and_ddim_follows() {
    let vars = VarMap::new();
    let net = ConditionalUnet1D::new(
        &config(false),
        SeededVarMap::builder(&vars, 8, DType::F32, &DEV),
    )
    .unwrap();
    let sched = policy::schedule::ddpm::DdpmSchedule::squaredcos_cap_v2(100);
    // Epsilon prediction learns the observation's say slower than the EDM teacher does.
    let bar = indicatif::ProgressBar::hidden();
    let loss = |_: usize, r: &mut rand::rngs::StdRng| {
        let (x0, obs) = batch(r, 64);
        policy::loss::ddpm_loss(&net, &sched, &x0, &obs, r)
    };
    run_training(&vars, &run(1200, 9, 2e-3, 50), &bar, loss, || Ok(None)).unwrap();
    let n = 256;
    let sample = sample_cfg(InitialNoise::Unit);
    // DDPM's ancestral noise keeps both modes in the ambiguous context.
    let ddpm = points(
        &policy::sampler::sample_ddpm(
            &net,
            &sched,
            &context_obs(2, n),
            &sample,
            &mut rng::seeded(1),
        )
        .unwrap(),
    );
    let (shares, near) = mode_shares(&ddpm);
    eprintln!("ddpm ambiguous: shares {shares:?}, near {near:.2}");
    assert!(
        shares.iter().all(|s| (0.25..=0.75).contains(s)),
        "ddpm keeps both modes: {shares:?}"
    );
    assert!(near > 0.8, "ddpm samples sit on the modes: {near}");
    for context in 0..2 {
        let obs = context_obs(context, n);
        let ddim = points(
            &policy::sampler::sample_ddim(&net, &sched, &obs, &sample, &mut rng::seeded(2))
                .unwrap(),
        );
        let (shares, near) = mode_shares(&ddim);
        eprintln!("ddim context {context}: shares {shares:?}, near {near:.2}");
        assert!(
            shares[context] > 0.95 && near > 0.9,
            "ddim context {context}: {shares:?} {near}"
        );
    }
}
