//! Closed-form properties of the networks and denoisers (`docs/spec/policy.md` sections 1.2, 2.4, 3.3, 5.1).

mod common;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use common::max_abs_diff;
use policy::denoiser::{student_jump, teacher_denoise};
use policy::loss::{CtmLossConfig, Distillation};
use policy::nn::activation::mish;
use policy::nn::blocks::{sinusoidal_embedding, Upsample1d};
use policy::nn::init::SeededVarMap;
use policy::nn::store::{frozen_builder, frozen_tensors};
use policy::nn::{ConditionalUnet1D, Mode, UnetConfig};
use policy::prefix::Prefix;
use policy::rng;
use policy::schedule::karras::Edm;
use policy::warm_start::student_from_teacher;

const DEV: Device = Device::Cpu;

fn tiny(s_conditioning: bool) -> UnetConfig {
    UnetConfig {
        input_dim: 3,
        obs_dim: 5,
        down_dims: vec![16, 32],
        kernel_size: 5,
        n_groups: 8,
        step_embed_dim: 16,
        s_conditioning,
        prefix_conditioning: false,
        dropout_down_up: 0.2,
        dropout_mid: 0.2,
    }
}

fn seeded_unet(config: &UnetConfig, seed: u64) -> (VarMap, ConditionalUnet1D) {
    let varmap = VarMap::new();
    let unet = ConditionalUnet1D::new(
        config,
        SeededVarMap::builder(&varmap, seed, DType::F32, &DEV),
    )
    .unwrap();
    (varmap, unet)
}

fn batch(seed: u64, b: usize) -> (Tensor, Tensor) {
    let mut r = rng::seeded(seed);
    (
        rng::randn(&mut r, (b, 8, 3), &DEV).unwrap(),
        rng::randn(&mut r, (b, 5), &DEV).unwrap(),
    )
}

#[test]
fn the_same_seed_builds_the_same_network() {
    let (a, _) = seeded_unet(&tiny(false), 3);
    let (b, _) = seeded_unet(&tiny(false), 3);
    let (c, _) = seeded_unet(&tiny(false), 4);
    let (fa, fb, fc) = (frozen_tensors(&a), frozen_tensors(&b), frozen_tensors(&c));
    let name = "down_modules.0.0.blocks.0.block.0.weight";
    assert_eq!(max_abs_diff(&fa[name], &fb[name]), 0.0);
    assert!(max_abs_diff(&fa[name], &fc[name]) > 0.0);
}

#[test]
fn a_prefix_comes_back_as_given_and_only_a_prefix_network_takes_one() {
    let (_, plain) = seeded_unet(&tiny(false), 1);
    let given = UnetConfig {
        prefix_conditioning: true,
        ..tiny(false)
    };
    assert_eq!(
        given.input_channels(),
        4,
        "the sample's channels and the mask"
    );
    let (_, conditioned) = seeded_unet(&given, 1);
    let edm = Edm::default();
    let (x, obs) = batch(2, 2);
    let (running, _) = batch(3, 2);
    let prefix = Prefix::leading(&running, &[3, 0]).unwrap();
    let d = |net, p| teacher_denoise(net, &edm, &x, &[2.0, 2.0], &obs, p, &mut Mode::Eval);
    let err = d(&plain, Some(&prefix)).unwrap_err().to_string();
    assert!(err.contains("--prefix-rows"), "{err}");
    let out = d(&conditioned, Some(&prefix)).unwrap();
    let head = |t: &Tensor, b: usize, n: usize| t.narrow(0, b, 1).unwrap().narrow(1, 0, n).unwrap();
    assert_eq!(max_abs_diff(&head(&out, 0, 3), &head(&running, 0, 3)), 0.0);
    // No prefix given is the empty one; a given prefix changes the rows after it too.
    let none = d(&conditioned, None).unwrap();
    let empty = d(&conditioned, Some(&Prefix::empty(&x).unwrap())).unwrap();
    assert_eq!(max_abs_diff(&none, &empty), 0.0);
    let rest = |t: &Tensor| t.narrow(0, 0, 1).unwrap().narrow(1, 3, 5).unwrap();
    assert!(max_abs_diff(&rest(&out), &rest(&none)) > 0.0);
    // The sample without a prefix is untouched by the empty one.
    assert_eq!(max_abs_diff(&head(&out, 1, 8), &head(&none, 1, 8)), 0.0);
    // The student's jump hands the given rows back as well.
    let (_, student) = seeded_unet(
        &UnetConfig {
            prefix_conditioning: true,
            ..tiny(true)
        },
        1,
    );
    let g = student_jump(
        &student,
        &edm,
        &x,
        &[5.0, 5.0],
        &[0.02, 0.02],
        &obs,
        Some(&prefix),
        &mut Mode::Eval,
    )
    .unwrap();
    assert_eq!(max_abs_diff(&head(&g, 0, 3), &head(&running, 0, 3)), 0.0);
}

#[test]
fn teacher_is_the_identity_at_sigma_min() {
    let (_, unet) = seeded_unet(&tiny(false), 1);
    let edm = Edm::default();
    let (x, obs) = batch(2, 4);
    let d = teacher_denoise(
        &unet,
        &edm,
        &x,
        &[edm.sigma_min; 4],
        &obs,
        None,
        &mut Mode::Eval,
    )
    .unwrap();
    assert_eq!(max_abs_diff(&d, &x), 0.0, "D(x, sigma_min) = x exactly");
    let d = teacher_denoise(&unet, &edm, &x, &[1.0; 4], &obs, None, &mut Mode::Eval).unwrap();
    assert!(max_abs_diff(&d, &x) > 1e-3, "and not elsewhere");
}

#[test]
fn student_jump_to_itself_is_the_identity() {
    let (_, unet) = seeded_unet(&tiny(true), 1);
    let (x, obs) = batch(3, 2);
    let g = student_jump(
        &unet,
        &Edm::default(),
        &x,
        &[5.0, 0.7],
        &[5.0, 0.7],
        &obs,
        None,
        &mut Mode::Eval,
    )
    .unwrap();
    assert!(max_abs_diff(&g, &x) < 1e-6);
}

#[test]
fn warm_started_student_is_one_euler_step_of_the_teacher() {
    let edm = Edm::default();
    let (teacher_vars, teacher) = seeded_unet(&tiny(false), 11);
    let student_tensors = student_from_teacher(&frozen_tensors(&teacher_vars), 16).unwrap();
    let student = ConditionalUnet1D::new(
        &tiny(true),
        frozen_builder(student_tensors, DType::F32, &DEV),
    )
    .unwrap();
    let (x, obs) = batch(5, 3);
    let t = [80.0, 3.0, 0.5];
    let s = [12.0, 0.02, 0.3];
    let g = student_jump(&student, &edm, &x, &t, &s, &obs, None, &mut Mode::Eval).unwrap();
    // (s/t) x + (1 - s/t) D_teacher(x, t)
    let d = teacher_denoise(&teacher, &edm, &x, &t, &obs, None, &mut Mode::Eval).unwrap();
    let keep: Vec<f64> = t.iter().zip(&s).map(|(t, s)| s / t).collect();
    let keep_t = policy::denoiser::per_sample(&keep, &DEV).unwrap();
    let mix_t =
        policy::denoiser::per_sample(&keep.iter().map(|k| 1.0 - k).collect::<Vec<_>>(), &DEV)
            .unwrap();
    let euler = (x.broadcast_mul(&keep_t).unwrap() + d.broadcast_mul(&mix_t).unwrap()).unwrap();
    assert!(
        max_abs_diff(&g, &euler) < 1e-5,
        "{}",
        max_abs_diff(&g, &euler)
    );
}

#[test]
fn ctm_gradients_reach_the_student_only() {
    let edm = Edm {
        bins: 10,
        ..Edm::default()
    };
    let (teacher_vars, teacher_train) = seeded_unet(&tiny(false), 21);
    drop(teacher_train);
    let teacher = ConditionalUnet1D::new(
        &tiny(false),
        frozen_builder(frozen_tensors(&teacher_vars), DType::F32, &DEV),
    )
    .unwrap();
    // the student is a trainable VarMap warm-started from the teacher
    let student_vars = VarMap::new();
    let warm = student_from_teacher(&frozen_tensors(&teacher_vars), 16).unwrap();
    {
        let mut data = student_vars.data().lock().unwrap();
        for (name, t) in warm {
            data.insert(name, Var::from_tensor(&t).unwrap());
        }
    }
    let student = ConditionalUnet1D::new(
        &tiny(true),
        SeededVarMap::builder(&student_vars, 0, DType::F32, &DEV),
    )
    .unwrap();
    let target_tensors = frozen_tensors(&student_vars);
    let target = ConditionalUnet1D::new(
        &tiny(true),
        frozen_builder(target_tensors.clone(), DType::F32, &DEV),
    )
    .unwrap();

    let (x0, obs) = batch(9, 6);
    let x0 = x0.clamp(-1f32, 1f32).unwrap();
    let distill = Distillation {
        student: &student,
        target: &target,
        teacher: &teacher,
        edm,
        prefix_rows: 0,
    };
    let cfg = CtmLossConfig {
        dsm_weight: 0.0,
        ..Default::default()
    };
    let loss = distill.loss(&x0, &obs, &cfg, &mut rng::seeded(4)).unwrap();
    let grads = loss.total.backward().unwrap();

    let mut nonzero = 0;
    for (name, var) in student_vars.data().lock().unwrap().iter() {
        if let Some(g) = grads.get(var.as_tensor()) {
            if g.abs()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
                > 0.0
            {
                nonzero += 1;
            }
        } else {
            assert!(name.contains("never"), "{name} has no gradient entry");
        }
    }
    assert!(
        nonzero > 10,
        "the CTM term moves the student ({nonzero} tensors)"
    );
    // The teacher only produces x_u, which is detached: its weights are not even in the graph.
    for (name, t) in frozen_tensors(&teacher_vars).iter() {
        assert!(grads.get(t).is_none(), "teacher {name} received a gradient");
    }
    // The target's weights are in the graph (the student's output passes through it) but are constants,
    // not variables, and none of them is a tensor the optimiser steps.
    let trainable: Vec<_> = student_vars
        .all_vars()
        .iter()
        .map(|v| v.as_tensor().id())
        .collect();
    for (name, t) in &target_tensors {
        assert!(!t.is_variable(), "target {name} is a variable");
        assert!(!trainable.contains(&t.id()), "target {name} is trainable");
    }
}

#[test]
fn upsample_matches_a_direct_transposed_convolution() {
    // y[o, j] = b[o] + sum_i sum_k x[i, l] w[i, o, k] with j = 2 l + k - 1 (stride 2, padding 1).
    let (c, t) = (2, 5);
    let varmap = VarMap::new();
    let up = Upsample1d::new(c, SeededVarMap::builder(&varmap, 8, DType::F32, &DEV)).unwrap();
    let w: Vec<f32> = frozen_tensors(&varmap)["conv.weight"]
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let bias: Vec<f32> = frozen_tensors(&varmap)["conv.bias"].to_vec1().unwrap();
    let x = Var::from_tensor(&rng::randn(&mut rng::seeded(1), (1, c, t), &DEV).unwrap()).unwrap();
    let y = up.forward(x.as_tensor()).unwrap();
    assert_eq!(y.dims(), &[1, c, 2 * t]);
    let xv: Vec<f32> = x.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
    let yv: Vec<f32> = y.flatten_all().unwrap().to_vec1().unwrap();
    for o in 0..c {
        for j in 0..2 * t {
            let mut acc = bias[o];
            for i in 0..c {
                for k in 0..4 {
                    let pos = j as i64 + 1 - k as i64;
                    if pos >= 0 && pos % 2 == 0 && ((pos / 2) as usize) < t {
                        acc += xv[i * t + (pos / 2) as usize] * w[(i * c + o) * 4 + k];
                    }
                }
            }
            assert!((yv[o * 2 * t + j] - acc).abs() < 1e-5, "o {o} j {j}");
        }
    }
    // and it has a backward pass (candle's conv_transpose1d does not)
    let grads = y.sum_all().unwrap().backward().unwrap();
    assert!(grads.get(x.as_tensor()).is_some());
}

#[test]
fn mish_and_embedding_closed_forms() {
    let x = Tensor::new(&[-3.0f32, 0.0, 1.0, 100.0], &DEV).unwrap();
    let m: Vec<f32> = mish(&x).unwrap().to_vec1().unwrap();
    let expect = |v: f64| v * (v.exp().ln_1p()).tanh();
    for (got, v) in m.iter().zip([-3.0, 0.0, 1.0, 100.0]) {
        assert!(
            (*got as f64 - expect(v)).abs() < 1e-5,
            "{got} vs {}",
            expect(v)
        );
    }
    // gradient stays finite far out (candle's mish gives NaN past ~89)
    let xv = Var::from_tensor(&Tensor::new(&[95.0f32, -95.0], &DEV).unwrap()).unwrap();
    let g = mish(xv.as_tensor())
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    let gv: Vec<f32> = g.get(xv.as_tensor()).unwrap().to_vec1().unwrap();
    assert!(gv.iter().all(|v| v.is_finite()), "{gv:?}");

    let e: Vec<f32> = sinusoidal_embedding(&Tensor::new(&[2.0f32], &DEV).unwrap(), 8)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    // half 4, f_j = exp(-j ln(10000) / 3)
    for j in 0..4 {
        let f = (-(j as f64) * (10000f64).ln() / 3.0).exp();
        assert!((e[j] as f64 - (2.0 * f).sin()).abs() < 1e-6);
        assert!((e[4 + j] as f64 - (2.0 * f).cos()).abs() < 1e-6);
    }
}

#[test]
fn dropout_is_seeded_and_scaled() {
    let x = Tensor::ones((1000, 10), DType::F32, &DEV).unwrap();
    let a = Mode::Train(&mut rng::seeded(5)).dropout(&x, 0.2).unwrap();
    let b = Mode::Train(&mut rng::seeded(5)).dropout(&x, 0.2).unwrap();
    assert_eq!(max_abs_diff(&a, &b), 0.0);
    let mean = a.mean_all().unwrap().to_scalar::<f32>().unwrap();
    assert!(
        (mean - 1.0).abs() < 0.03,
        "inverted dropout keeps the mean: {mean}"
    );
    let zeros = a
        .eq(0f32)
        .unwrap()
        .to_dtype(DType::F32)
        .unwrap()
        .mean_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!((zeros - 0.2).abs() < 0.02);
    assert_eq!(max_abs_diff(&Mode::Eval.dropout(&x, 0.2).unwrap(), &x), 0.0);
}
