//! Learning on generated data: a two-mode action distribution (`common::two_modes`). The EDM teacher must
//! reproduce it (both modes, small MMD), and the distilled consistency student must match the teacher in 1
//! and 3 steps.

mod common;

use std::time::Instant;

use candle_core::DType;
use candle_nn::VarMap;
use common::two_modes::*;
use policy::nn::init::SeededVarMap;
use policy::nn::store::frozen_tensors;
use policy::nn::ConditionalUnet1D;
use policy::rng;
use policy::sampler::{sample_consistency, sample_heun, InitialNoise};
use policy::schedule::karras::Edm;
use policy::train::run_training;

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
            None,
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
                None,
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
    let steps: usize = std::env::var("LEARNING_DISTILL_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let (student, report) = distill_student(&teacher, edm, 0, steps);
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
                    None,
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
