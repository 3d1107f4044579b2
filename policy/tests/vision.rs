//! Image encoder pieces: crops, input scaling, SpatialSoftmax's closed form, and backprop through the whole
//! camera encoder against finite differences (conv2d's input gradient included).

mod common;

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use policy::nn::init::SeededVarMap;
use policy::nn::store::frozen_builder;
use policy::nn::vision::{crop, images_to_input, CameraEncoder, Crop, SpatialSoftmax};
use policy::rng;

const DEV: Device = Device::Cpu;

/// Value of the top-left pixel of sample `b`'s first channel.
fn top_left(images: &Tensor, b: usize) -> f32 {
    images
        .get(b)
        .unwrap()
        .get(0)
        .unwrap()
        .get(0)
        .unwrap()
        .get(0)
        .unwrap()
        .to_scalar()
        .unwrap()
}

#[test]
fn centre_and_random_crops() {
    let img = Tensor::arange(0f32, (2 * 84 * 84) as f32, &DEV)
        .unwrap()
        .reshape((2, 1, 84, 84))
        .unwrap();
    let c = crop(&img, 76, Crop::Center).unwrap();
    assert_eq!(c.dims(), &[2, 1, 76, 76]);
    let v: f32 = top_left(&c, 0);
    assert_eq!(v, (4 * 84 + 4) as f32, "centre offset is 4");
    // random offsets are 0..=7 (8 is never drawn), seeded, and differ per sample
    let mut offsets = std::collections::BTreeSet::new();
    for seed in 0..50 {
        let r = crop(&img, 76, Crop::Random(&mut rng::seeded(seed))).unwrap();
        for b in 0..2 {
            let v: f32 = top_left(&r, b);
            let local = v as usize - b * 84 * 84;
            offsets.insert((local / 84, local % 84));
        }
    }
    assert!(offsets.iter().all(|&(t, l)| t <= 7 && l <= 7));
    assert!(offsets.len() > 20, "offsets vary: {}", offsets.len());
    let a = crop(&img, 76, Crop::Random(&mut rng::seeded(3))).unwrap();
    let b = crop(&img, 76, Crop::Random(&mut rng::seeded(3))).unwrap();
    assert_eq!(
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap(),
        0.0
    );
    assert!(crop(&img, 90, Crop::Center).is_err());
}

#[test]
fn uint8_images_become_chw_in_minus_one_to_one() {
    // one 1x2 image: pixel 0 = (0, 128, 255), pixel 1 = (255, 0, 0)
    let rgb = Tensor::from_vec(vec![0u8, 128, 255, 255, 0, 0], (1, 1, 2, 3), &DEV).unwrap();
    let x: Vec<Vec<Vec<f32>>> = images_to_input(&rgb)
        .unwrap()
        .get(0)
        .unwrap()
        .to_vec3()
        .unwrap();
    assert_eq!(x[0], vec![vec![-1.0, 1.0]], "red channel");
    assert!((x[1][0][0] - (128.0 * 2.0 / 255.0 - 1.0)).abs() < 1e-6);
    assert_eq!(x[2], vec![vec![1.0, -1.0]], "blue channel");
}

#[test]
fn spatial_softmax_finds_a_peak() {
    // identity 1x1 conv over 2 channels: keypoint k is the soft-argmax of channel k
    let mut t = HashMap::new();
    t.insert(
        "nets.weight".to_string(),
        Tensor::eye(2, DType::F32, &DEV)
            .unwrap()
            .reshape((2, 2, 1, 1))
            .unwrap(),
    );
    t.insert(
        "nets.bias".to_string(),
        Tensor::zeros(2, DType::F32, &DEV).unwrap(),
    );
    let ss = SpatialSoftmax::new(2, 2, frozen_builder(t, DType::F32, &DEV)).unwrap();
    let (h, w) = (5, 9);
    let mut f = vec![0f32; 2 * h * w];
    f[2 * w + 6] = 50.0; // channel 0: row 2, col 6
    f[h * w + (4 * w)] = 50.0; // channel 1: row 4, col 0
    let feats = Tensor::from_vec(f, (1, 2, h, w), &DEV).unwrap();
    let kp: Vec<f32> = ss
        .forward(&feats)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let x = |col: usize| -1.0 + 2.0 * col as f32 / (w - 1) as f32;
    let y = |row: usize| -1.0 + 2.0 * row as f32 / (h - 1) as f32;
    let want = [x(6), y(2), x(0), y(4)];
    for (g, e) in kp.iter().zip(want) {
        assert!((g - e).abs() < 1e-4, "{kp:?} vs {want:?}");
    }
}

#[test]
fn camera_encoder_gradients_match_finite_differences() {
    let vars = VarMap::new();
    let enc = CameraEncoder::small_cnn(
        &[8, 16],
        4,
        6,
        SeededVarMap::builder(&vars, 2, DType::F64, &DEV),
    )
    .unwrap();
    let x = rng::randn(&mut rng::seeded(1), (2, 3, 12, 12), &DEV)
        .unwrap()
        .to_dtype(DType::F64)
        .unwrap();
    let probe = rng::randn(&mut rng::seeded(2), (2, 6), &DEV)
        .unwrap()
        .to_dtype(DType::F64)
        .unwrap();
    let loss = || {
        (enc.forward(&x).unwrap() * &probe)
            .unwrap()
            .sum_all()
            .unwrap()
    };
    let names = [
        "backbone.layers.0.conv.weight",
        "backbone.layers.1.norm.weight",
        "pool.nets.weight",
        "linear.weight",
    ];
    common::assert_gradients_match_finite_differences(&vars, &names, loss);
}

#[test]
fn observation_window_is_frame_major_and_fits_the_unet() {
    let cfg = policy::config::PolicyConfig::preset("lite").unwrap();
    let vars = VarMap::new();
    let enc = policy::nn::observation::ObservationEncoder::new(
        &cfg,
        SeededVarMap::builder(&vars, 1, DType::F32, &DEV),
    )
    .unwrap();
    assert!(vars
        .data()
        .lock()
        .unwrap()
        .contains_key("obs_encoder.wrist.backbone.layers.0.conv.weight"));
    let b = 3;
    let mut r = rng::seeded(4);
    let images: Vec<Vec<Tensor>> = (0..2)
        .map(|_| {
            (0..2)
                .map(|_| rng::randn(&mut r, (b, 3, 84, 84), &DEV).unwrap())
                .collect()
        })
        .collect();
    let states: Vec<Tensor> = (0..2)
        .map(|f| Tensor::full(f as f32 + 10.0, (b, 11), &DEV).unwrap())
        .collect();
    let window = enc.encode_window(&images, &states, Crop::Center).unwrap();
    assert_eq!(window.dims(), &[b, cfg.teacher_unet().obs_dim]);
    let per_frame = cfg.frame_features();
    let row: Vec<f32> = window.get(0).unwrap().to_vec1().unwrap();
    // [frame 0: cams (64) | state (11)] [frame 1: cams | state]
    assert!(row[per_frame - 11..per_frame].iter().all(|&v| v == 10.0));
    assert!(row[2 * per_frame - 11..].iter().all(|&v| v == 11.0));
}

#[test]
fn paper_encoder_is_robomimic_sized() {
    // docs/spec/policy.md 5.5: ResNet-18 trunk 11,176,512 + SpatialSoftmax 1x1 conv 16,416 + Linear 4,160 per camera.
    let paper = policy::config::PolicyConfig::preset("paper").unwrap();
    let inv = policy::nn::inventory::ParamInventory::default();
    let enc = policy::nn::observation::ObservationEncoder::new(&paper, inv.builder()).unwrap();
    assert_eq!(inv.count(), 22_394_176);
    let shapes = inv.shapes();
    assert_eq!(
        shapes["obs_encoder.base.backbone.nets.0.weight"],
        vec![64, 3, 7, 7]
    );
    assert_eq!(
        shapes["obs_encoder.base.backbone.nets.7.0.downsample.0.weight"],
        vec![512, 256, 1, 1]
    );
    assert_eq!(
        shapes["obs_encoder.wrist.backbone.nets.4.1.bn2.weight"],
        vec![64]
    );
    assert_eq!(
        shapes["obs_encoder.base.pool.nets.weight"],
        vec![32, 512, 1, 1]
    );
    // 84x84 -> centre crop 76 -> 512 x 3 x 3 -> 32 keypoints -> 64 features
    let img = Tensor::zeros((1, 3, 84, 84), DType::F32, &DEV).unwrap();
    let f = enc.encode_camera(0, &img, Crop::Center).unwrap();
    assert_eq!(f.dims(), &[1, 64]);
}

#[test]
fn paper_encoder_inference_kernels_agree_with_the_training_path() {
    // Frozen weights on the CPU in f32 run nn/im2col.rs (and nn/skinny.rs where few positions remain, as in
    // layer3/layer4); trainable variables run the differentiable convolution. Batch 1 is the server's case,
    // batch 3 a frozen encoder in distillation.
    let paper = policy::config::PolicyConfig::preset("paper").unwrap();
    let vars = VarMap::new();
    let trained = policy::nn::observation::ObservationEncoder::new(
        &paper,
        SeededVarMap::builder(&vars, 4, DType::F32, &DEV),
    )
    .unwrap();
    let frozen = policy::nn::observation::ObservationEncoder::new(
        &paper,
        frozen_builder(policy::nn::store::frozen_tensors(&vars), DType::F32, &DEV),
    )
    .unwrap();
    for b in [1, 3] {
        let img = rng::randn(&mut rng::seeded(b as u64), (b, 3, 84, 84), &DEV).unwrap();
        let want = trained.encode_camera(1, &img, Crop::Center).unwrap();
        let got = frozen.encode_camera(1, &img, Crop::Center).unwrap();
        let scale = common::max_abs(&want);
        let diff = common::max_abs_diff(&want, &got);
        assert!(scale > 0.0, "features are all zero: nothing compared");
        assert!(
            diff <= 1e-4 * scale.max(1.0),
            "batch {b}: paths differ by {diff} (scale {scale})"
        );
    }
}

#[test]
fn paper_encoder_trains_end_to_end() {
    // A backward pass through both ResNet-18 trunks reaches every parameter (candle's max pool 3/2 has no
    // backward; the trunk's training path pools through strided views instead).
    let paper = policy::config::PolicyConfig::preset("paper").unwrap();
    let vars = VarMap::new();
    let encoder = policy::nn::observation::ObservationEncoder::new(
        &paper,
        SeededVarMap::builder(&vars, 5, DType::F32, &DEV),
    )
    .unwrap();
    let img = rng::randn(&mut rng::seeded(6), (2, 3, 84, 84), &DEV).unwrap();
    let features = encoder.encode_camera(0, &img, Crop::Center).unwrap();
    let grads = features
        .sqr()
        .unwrap()
        .sum_all()
        .unwrap()
        .backward()
        .unwrap();
    let camera_vars: Vec<_> = vars
        .data()
        .lock()
        .unwrap()
        .iter()
        .filter(|(name, _)| name.contains("base"))
        .map(|(name, v)| (name.clone(), v.clone()))
        .collect();
    assert!(
        !camera_vars.is_empty(),
        "no parameters of the base camera's trunk"
    );
    for (name, var) in &camera_vars {
        let g = grads
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("no gradient for {name}"));
        assert!(common::max_abs(g).is_finite(), "{name}");
    }
    let conv1 = camera_vars
        .iter()
        .find(|(n, _)| n.contains("nets.0.weight"))
        .expect("the first convolution");
    assert!(common::max_abs(grads.get(conv1.1.as_tensor()).unwrap()) > 0.0);
}
