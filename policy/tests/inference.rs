//! Robot-side inference: frames encoded once on arrival, the cached window sampled, chunks unnormalised.

mod common;

use candle_core::{DType, Device, Tensor};
use policy::checkpoint::{NetworkKind, Normalizers};
use policy::config::PolicyConfig;
use policy::inference::Policy;
use policy::rng;
use policy::sampler::{SampleConfig, SamplerKind};

const DEV: Device = Device::Cpu;

fn student_policy() -> (Policy, Normalizers, PolicyConfig) {
    let mut config = PolicyConfig::preset("lite").unwrap();
    config.unet.down_dims = vec![16, 32];
    config.unet.step_embed_dim = 16;
    let ckpt = common::random_checkpoint(&config, NetworkKind::ConsistencyStudent);
    (
        Policy::from_checkpoint(&ckpt, DType::F32, &DEV).unwrap(),
        ckpt.normalizers.clone(),
        config,
    )
}

fn frame(seed: u64) -> Vec<Tensor> {
    let mut r = rng::seeded(seed);
    (0..2)
        .map(|_| rng::uniform(&mut r, -1.0, 1.0, (1, 3, 84, 84), &DEV).unwrap())
        .collect()
}

#[test]
fn frames_are_encoded_once_and_chunks_come_back_unnormalised() {
    let (mut policy, normalizers, config) = student_policy();
    let cfg = SampleConfig {
        horizon: config.horizon,
        action_dim: 13,
        initial: Default::default(),
        chaining: Default::default(),
        heun_bins: None,
        ddim_steps: 15,
    };
    assert!(
        policy
            .sample(SamplerKind::Cp1, &cfg, &mut rng::seeded(0))
            .is_err(),
        "no frame yet"
    );
    policy.push_frame(10.0, &frame(1), &[0.1; 11]).unwrap();
    // one frame: the window repeats it, as the dataset pads episode starts
    let first = policy
        .sample(SamplerKind::Cp1, &cfg, &mut rng::seeded(0))
        .unwrap();
    assert_eq!(first.stamp_s, 10.0);
    for (k, t) in [(2, 10.1), (3, 10.2)] {
        policy.push_frame(t, &frame(k), &[0.2; 11]).unwrap();
    }
    assert_eq!(
        policy.frames_encoded(),
        3,
        "each frame encoded exactly once"
    );
    for sampler in [SamplerKind::Cp1, SamplerKind::Cp3] {
        let chunk = policy.sample(sampler, &cfg, &mut rng::seeded(4)).unwrap();
        assert_eq!(chunk.stamp_s, 10.2, "stamped with the newest observation");
        assert_eq!(chunk.actions.len(), 16);
        for row in &chunk.actions {
            assert_eq!(row.len(), 13);
            for (i, v) in row.iter().enumerate() {
                // clamped to [-1, 1] before unnormalising: inside the fitted range (identity dims in [-1, 1])
                let (lo, hi) = if normalizers.action.scale[i] == 1.0 {
                    (-1.0, 1.0)
                } else {
                    (normalizers.action.min[i], normalizers.action.max[i])
                };
                assert!(
                    v.is_finite() && (*v as f64) >= lo - 1e-4 && (*v as f64) <= hi + 1e-4,
                    "action {i} = {v}"
                );
            }
        }
    }
    // the same seed gives the same chunk
    let a = policy
        .sample(SamplerKind::Cp1, &cfg, &mut rng::seeded(9))
        .unwrap();
    let b = policy
        .sample(SamplerKind::Cp1, &cfg, &mut rng::seeded(9))
        .unwrap();
    assert_eq!(a, b);
    assert!(
        policy
            .sample(SamplerKind::Heun, &cfg, &mut rng::seeded(0))
            .is_err(),
        "a student has no Heun sampler"
    );
    assert!(
        policy.push_frame(10.3, &frame(4), &[f64::NAN; 11]).is_err(),
        "NaN state rejected"
    );
    policy.reset();
    assert!(
        policy
            .sample(SamplerKind::Cp1, &cfg, &mut rng::seeded(0))
            .is_err(),
        "reset forgets frames"
    );
}

#[test]
fn narrow_weights_keep_the_committed_students_chunks_within_a_hundredth_of_f32() {
    // The acceptance bound of `--dtype`: in normalised action units (the network's own scale, [-1, 1] over
    // the demonstrations' range), every row of a chunk from f16 or bf16 weights is within 1e-2 of f32's.
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../checkpoints/lite-cp-lift-cube");
    let ckpt = policy::checkpoint::Checkpoint::load(&dir, &DEV).unwrap();
    let config = ckpt.meta.config.clone();
    let cfg = SampleConfig {
        horizon: config.horizon,
        action_dim: config.action_dim,
        initial: Default::default(),
        chaining: Default::default(),
        heun_bins: None,
        ddim_steps: 15,
    };
    let size = config.observation.image_size;
    let cameras = config.observation.cameras.len();
    let state_dim = config.observation.state_dim;
    let normalised = |weights: DType, sampler: SamplerKind| -> Tensor {
        let mut policy = Policy::from_checkpoint(&ckpt, weights, &DEV).unwrap();
        let mut r = rng::seeded(11);
        for k in 0..config.n_obs_steps {
            let images: Vec<Tensor> = (0..cameras)
                .map(|_| rng::uniform(&mut r, -1.0, 1.0, (1, 3, size, size), &DEV).unwrap())
                .collect();
            let state: Vec<f64> = ckpt
                .normalizers
                .state
                .min
                .iter()
                .zip(&ckpt.normalizers.state.max)
                .map(|(lo, hi)| lo + (hi - lo) * (0.3 + 0.1 * k as f64))
                .collect();
            assert_eq!(state.len(), state_dim);
            policy.push_frame(k as f64 * 0.1, &images, &state).unwrap();
        }
        let chunk = policy.sample(sampler, &cfg, &mut rng::seeded(5)).unwrap();
        let flat: Vec<f32> = chunk.actions.concat();
        let t = Tensor::from_vec(flat, (1, cfg.horizon, cfg.action_dim), &DEV).unwrap();
        ckpt.normalizers.action.normalize(&t).unwrap()
    };
    for sampler in [SamplerKind::Cp1, SamplerKind::Cp3] {
        let full = normalised(DType::F32, sampler);
        for weights in [DType::F16, DType::BF16] {
            let change = common::max_abs_diff(&full, &normalised(weights, sampler));
            assert!(
                change < 1e-2,
                "{sampler:?} with {weights:?} weights moves the chunk by {change}"
            );
            assert!(change > 0.0, "{weights:?}: the weights were not narrowed");
        }
    }
}
