//! PyTorch compatibility: state dicts of the reference module structure, saved from PyTorch as safetensors
//! (`tests/fixtures/make_unet_fixture.py` documents how), load through our checkpoint checks and give the
//! same outputs to 1e-4.

mod common;

use std::path::Path;

use candle_core::{DType, Device};
use policy::checkpoint::checked_unet_tensors;
use policy::nn::store::frozen_builder;
use policy::nn::{ConditionalUnet1D, Mode, UnetConfig};

const DEV: Device = Device::Cpu;

fn check(file: &str, s_conditioning: bool) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(file);
    let tensors = candle_core::safetensors::load(&path, &DEV)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let config = UnetConfig {
        input_dim: 13,
        obs_dim: 10,
        down_dims: vec![16, 32, 64],
        kernel_size: 5,
        n_groups: 8,
        step_embed_dim: 16,
        s_conditioning,
        prefix_conditioning: false,
        dropout_down_up: 0.0,
        dropout_mid: 0.0,
    };
    let weights = checked_unet_tensors(&tensors, &config).unwrap();
    let net = ConditionalUnet1D::new(&config, frozen_builder(weights, DType::F32, &DEV)).unwrap();
    let s = s_conditioning.then(|| &tensors["input.s_timestep"]);
    let out = net
        .forward(
            &tensors["input.sample"],
            &tensors["input.timestep"],
            s,
            &tensors["input.global_cond"],
            &mut Mode::Eval,
        )
        .unwrap();
    let want = &tensors["output"];
    assert_eq!(out.dims(), want.dims());
    let diff = common::max_abs_diff(&out, want);
    let scale = common::max_abs(want);
    assert!(
        diff <= 1e-4 * scale.max(1.0),
        "{file}: max difference {diff} (outputs up to {scale})"
    );
}

#[test]
fn diffusion_policy_unet_from_pytorch_gives_the_same_output() {
    check("dp_unet_teacher.safetensors", false);
}

#[test]
fn consistency_student_unet_from_pytorch_gives_the_same_output() {
    check("cp_unet_student.safetensors", true);
}
