//! Backprop through the whole UNet agrees with finite differences (guards against candle ops that drop or
//! miscompute gradients, `docs/spec/dependencies.md`).

mod common;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use policy::nn::init::SeededVarMap;
use policy::nn::{ConditionalUnet1D, Mode, UnetConfig};
use policy::rng;

const DEV: Device = Device::Cpu;

#[test]
fn unet_gradients_match_finite_differences() {
    let config = UnetConfig {
        input_dim: 3,
        obs_dim: 4,
        down_dims: vec![8, 16],
        kernel_size: 3,
        n_groups: 4,
        step_embed_dim: 8,
        s_conditioning: true,
        prefix_conditioning: false,
        dropout_down_up: 0.0,
        dropout_mid: 0.0,
    };
    let vars = VarMap::new();
    let net =
        ConditionalUnet1D::new(&config, SeededVarMap::builder(&vars, 1, DType::F64, &DEV)).unwrap();
    let mut r = rng::seeded(2);
    let x = rng::randn(&mut r, (2, 8, 3), &DEV)
        .unwrap()
        .to_dtype(DType::F64)
        .unwrap();
    let obs = rng::randn(&mut r, (2, 4), &DEV)
        .unwrap()
        .to_dtype(DType::F64)
        .unwrap();
    let t = Tensor::new(&[-300.0f64, 100.0], &DEV).unwrap();
    let s = Tensor::new(&[-900.0f64, 50.0], &DEV).unwrap();
    let probe = rng::randn(&mut r, (2, 8, 3), &DEV)
        .unwrap()
        .to_dtype(DType::F64)
        .unwrap();
    let loss = |net: &ConditionalUnet1D| -> Tensor {
        let y = net
            .forward(&x, &t, Some(&s), &obs, &mut Mode::Eval)
            .unwrap();
        (y * &probe).unwrap().sum_all().unwrap()
    };
    let names = [
        "diffusion_step_encoder.1.weight",
        "down_modules.0.0.blocks.0.block.0.weight",
        "down_modules.0.0.blocks.0.block.1.weight",
        "down_modules.0.0.cond_encoder.1.weight",
        "down_modules.0.0.residual_conv.weight",
        "down_modules.0.2.conv.weight",
        "mid_modules.0.blocks.1.block.0.bias",
        "up_modules.0.0.blocks.0.block.0.weight",
        "up_modules.0.2.conv.weight",
        "up_modules.0.2.conv.bias",
        "final_conv.1.weight",
    ];
    common::assert_gradients_match_finite_differences(&vars, &names, || loss(&net));
}

#[test]
fn our_conv1d_computes_what_candles_forward_does() {
    // candle's conv1d forward is right for contiguous kernels; ours must agree with it everywhere.
    for (b, c_in, c_out, k, stride, padding, l) in [
        (2, 3, 4, 1, 1, 0, 8),
        (2, 3, 4, 3, 1, 1, 8),
        (3, 8, 8, 3, 2, 1, 8),
        (1, 4, 2, 5, 1, 2, 4),
        (2, 4, 4, 3, 2, 1, 7),
    ] {
        let vars = VarMap::new();
        let conv = policy::nn::conv::Conv1d::new(
            c_in,
            c_out,
            k,
            stride,
            padding,
            SeededVarMap::builder(&vars, 3, DType::F64, &DEV),
        )
        .unwrap();
        let w = vars.data().lock().unwrap()["weight"].as_tensor().clone();
        let bias = vars.data().lock().unwrap()["bias"].as_tensor().clone();
        let x = rng::randn(&mut rng::seeded(4), (b, c_in, l), &DEV)
            .unwrap()
            .to_dtype(DType::F64)
            .unwrap();
        let ours = conv.forward(&x).unwrap();
        let theirs = x
            .conv1d(&w, padding, stride, 1, 1)
            .unwrap()
            .broadcast_add(&bias.reshape((1, c_out, 1)).unwrap())
            .unwrap();
        assert_eq!(ours.dims(), theirs.dims());
        let diff = common::max_abs_diff(&ours, &theirs);
        assert!(
            diff < 1e-12,
            "k {k} stride {stride} padding {padding} l {l}: {diff}"
        );
    }
}

/// (batch, C_in, C_out, K, stride, padding, H, W): the lite trunk's 3x3/2, ResNet's 7x7/2 stem, its 1x1/2
/// downsample, a 3x3/1, a plain 1x1 (SpatialSoftmax), and odd sizes where the stride cuts the last row off.
type Conv2dCase = (usize, usize, usize, usize, usize, usize, usize, usize);

const CONV2D_CASES: [Conv2dCase; 5] = [
    (2, 3, 4, 3, 2, 1, 9, 10),
    (1, 3, 5, 7, 2, 3, 15, 13),
    (2, 4, 6, 1, 2, 0, 7, 8),
    (2, 2, 3, 3, 1, 1, 6, 5),
    (3, 2, 2, 1, 1, 0, 4, 4),
];

/// Our im2col conv2d with its input held as a variable `input`, so both can be checked for gradients.
fn conv2d_case(
    (b, c_in, c_out, k, stride, padding, h, w): (
        usize,
        usize,
        usize,
        usize,
        usize,
        usize,
        usize,
        usize,
    ),
) -> (VarMap, policy::nn::conv2d::Conv2d, Tensor) {
    let vars = VarMap::new();
    let vb = SeededVarMap::builder(&vars, 5, DType::F64, &DEV);
    let conv =
        policy::nn::conv2d::Conv2d::new(c_in, c_out, k, stride, padding, vb.clone()).unwrap();
    let x = vb
        .get_with_hints(
            (b, c_in, h, w),
            "input",
            candle_nn::Init::Randn {
                mean: 0.0,
                stdev: 1.0,
            },
        )
        .unwrap();
    (vars, conv, x)
}

#[test]
fn our_conv2d_computes_what_candles_forward_does() {
    for case in CONV2D_CASES {
        let (vars, conv, x) = conv2d_case(case);
        let (_, _, c_out, k, stride, padding, _, _) = case;
        let bias = vars.data().lock().unwrap()["bias"].as_tensor().clone();
        let ours = conv.forward(&x).unwrap();
        let theirs = x
            .conv2d(conv.weight(), padding, stride, 1, 1)
            .unwrap()
            .broadcast_add(&bias.reshape((1, c_out, 1, 1)).unwrap())
            .unwrap();
        assert_eq!(
            ours.dims(),
            theirs.dims(),
            "{k}x{k}/{stride} padding {padding}"
        );
        let diff = common::max_abs_diff(&ours, &theirs);
        assert!(diff < 1e-12, "{k}x{k}/{stride} padding {padding}: {diff}");
    }
}

#[test]
fn conv2d_gradients_match_finite_differences() {
    for case in CONV2D_CASES {
        let (vars, conv, x) = conv2d_case(case);
        // A fixed random projection of the output, so every output element carries a different weight.
        let y = conv.forward(&x).unwrap();
        let probe = rng::randn(&mut rng::seeded(9), y.shape(), &DEV)
            .unwrap()
            .to_dtype(DType::F64)
            .unwrap();
        common::assert_gradients_match_finite_differences(
            &vars,
            &["weight", "bias", "input"],
            || {
                (conv.forward(&x).unwrap() * &probe)
                    .unwrap()
                    .sum_all()
                    .unwrap()
            },
        );
    }
}
