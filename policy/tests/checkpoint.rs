//! Checkpoints: presets load, a saved network comes back identical, and corrupt or mismatched checkpoints are
//! errors that name the file or the tensor.

mod common;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use policy::checkpoint::{
    Checkpoint, CheckpointError, CheckpointMeta, NetworkKind, Normalizers, FORMAT_VERSION,
};
use policy::config::PolicyConfig;
use policy::nn::init::SeededVarMap;
use policy::nn::inventory::ParamInventory;
use policy::nn::store::{frozen_builder, frozen_tensors};
use policy::nn::{ConditionalUnet1D, Mode};
use policy::normalizer::Normalizer;
use policy::rng;

const DEV: Device = Device::Cpu;

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("policy-ckpt-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The lite preset shrunk so the test is instant.
fn small_config() -> PolicyConfig {
    let mut c = PolicyConfig::preset("lite").unwrap();
    c.unet.down_dims = vec![16, 32];
    c.unet.step_embed_dim = 16;
    c
}

fn normalizers() -> Normalizers {
    Normalizers {
        state: Normalizer::fit(&bus::layout::STATE_NAMES, &[vec![0.0; 11], vec![1.0; 11]]).unwrap(),
        action: Normalizer::fit(&bus::layout::ACTION_NAMES, &[vec![0.0; 13], vec![2.0; 13]])
            .unwrap(),
    }
}

/// A checkpoint of a seeded teacher saved to a fresh directory, with the network, its config and its variables.
fn saved(
    kind: NetworkKind,
    name: &str,
) -> (std::path::PathBuf, ConditionalUnet1D, PolicyConfig, VarMap) {
    let config = small_config();
    let meta = CheckpointMeta {
        format_version: FORMAT_VERSION,
        kind,
        step: 7,
        seed: 1,
        config: config.clone(),
    };
    let vars = VarMap::new();
    let net = ConditionalUnet1D::new(
        &meta.unet_config(),
        SeededVarMap::builder(&vars, 5, DType::F32, &DEV),
    )
    .unwrap();
    let dir = tmpdir(name);
    Checkpoint::from_varmap(meta, normalizers(), &vars)
        .save(&dir)
        .unwrap();
    (dir, net, config, vars)
}

#[test]
fn presets_parse_and_the_paper_unet_has_about_67m_parameters() {
    let paper = PolicyConfig::preset("paper").unwrap();
    let inv = ParamInventory::default();
    ConditionalUnet1D::new(&paper.teacher_unet(), inv.builder()).unwrap();
    let n = inv.count();
    eprintln!("paper teacher UNet: {n} parameters");
    assert!(
        (66_000_000..68_000_000).contains(&n),
        "paper UNet has {n} parameters"
    );
    let lite = PolicyConfig::preset("lite").unwrap();
    assert_eq!(lite.frame_features(), 2 * 32 + 11);
    assert!(PolicyConfig::preset("huge").is_err());
    let mut bad = lite.clone();
    bad.horizon = 10;
    assert!(
        PolicyConfig::from_json(&serde_json::to_string(&bad).unwrap()).is_err(),
        "10 is not divisible by 4"
    );
}

#[test]
fn a_saved_network_loads_with_identical_outputs() {
    let (dir, net, config, vars) = saved(NetworkKind::EdmTeacher, "roundtrip");
    let ckpt = Checkpoint::load(&dir, &DEV).unwrap();
    assert_eq!(ckpt.meta.step, 7);
    assert_eq!(ckpt.normalizers, normalizers());
    assert!(ckpt
        .tensors
        .contains_key("model.down_modules.0.0.blocks.0.block.0.weight"));
    let loaded = ckpt.frozen_unet(DType::F32, &DEV).unwrap();
    let mut r = rng::seeded(3);
    let x = rng::randn(&mut r, (2, config.horizon, config.action_dim), &DEV).unwrap();
    let obs = rng::randn(&mut r, (2, config.teacher_unet().obs_dim), &DEV).unwrap();
    let t = Tensor::new(&[10.0f32, -200.0], &DEV).unwrap();
    let a = net.forward(&x, &t, None, &obs, &mut Mode::Eval).unwrap();
    let b = loaded.forward(&x, &t, None, &obs, &mut Mode::Eval).unwrap();
    // Loaded weights run the inference kernels (nn/im2col.rs), the trained variables the differentiable
    // convolutions: the two sum in different orders, so they agree to rounding, not bit for bit.
    let diff = common::max_abs_diff(&a, &b);
    assert!(diff < 1e-5, "inference and training paths differ by {diff}");
    // The file itself loses nothing: the same weights, frozen without a round trip, give identical outputs.
    let frozen = ConditionalUnet1D::new(
        &config.teacher_unet(),
        frozen_builder(frozen_tensors(&vars), DType::F32, &DEV),
    )
    .unwrap();
    let c = frozen.forward(&x, &t, None, &obs, &mut Mode::Eval).unwrap();
    assert_eq!(common::max_abs_diff(&b, &c), 0.0);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_teacher_checkpoint_is_not_a_student() {
    let (dir, _, _, _) = saved(NetworkKind::EdmTeacher, "mismatch");
    let ckpt = Checkpoint::load(&dir, &DEV).unwrap();
    let student = ckpt.meta.config.student_unet();
    match ckpt.unet_tensors(&student) {
        Err(CheckpointError::Shape { name, .. }) => {
            assert!(name.ends_with("cond_encoder.1.weight"), "{name}")
        }
        other => panic!("expected a shape error, got {:?}", other.map(|m| m.len())),
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn corrupt_and_incomplete_checkpoints_are_clear_errors() {
    let (dir, _, _, _) = saved(NetworkKind::Ddpm, "corrupt");
    // a missing tensor is named
    let mut ckpt = Checkpoint::load(&dir, &DEV).unwrap();
    ckpt.tensors.remove("model.final_conv.1.bias");
    let err = ckpt.frozen_unet(DType::F32, &DEV).err().unwrap();
    assert!(err.to_string().contains("model.final_conv.1.bias"), "{err}");
    // an extra one too
    let mut ckpt = Checkpoint::load(&dir, &DEV).unwrap();
    ckpt.tensors.insert(
        "model.extra.weight".into(),
        Tensor::zeros(3, DType::F32, &DEV).unwrap(),
    );
    assert!(
        matches!(ckpt.frozen_unet(DType::F32, &DEV), Err(CheckpointError::Unexpected(v)) if v == ["model.extra.weight"])
    );
    // a truncated safetensors file
    let file = dir.join("model.safetensors");
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
    assert!(matches!(
        Checkpoint::load(&dir, &DEV),
        Err(CheckpointError::Corrupt { .. })
    ));
    // a config that parses but names no buildable network (it panicked in the tensor library at load)
    let good = std::fs::read_to_string(dir.join("config.json")).unwrap();
    for (field, bad) in [("down_dims", "[]"), ("n_groups", "0"), ("kernel_size", "4")] {
        let mut meta: serde_json::Value = serde_json::from_str(&good).unwrap();
        meta["config"]["unet"][field] = serde_json::from_str(bad).unwrap();
        std::fs::write(dir.join("config.json"), meta.to_string()).unwrap();
        let err = Checkpoint::load(&dir, &DEV).err().unwrap().to_string();
        assert!(
            err.contains("config.json") && err.contains("unet."),
            "{field}: {err}"
        );
    }
    // garbage config
    std::fs::write(dir.join("config.json"), "{ not json").unwrap();
    let err = Checkpoint::load(&dir, &DEV).err().unwrap();
    assert!(err.to_string().contains("config.json"), "{err}");
    // and a directory that is not a checkpoint at all
    assert!(matches!(
        Checkpoint::load(&tmpdir("absent"), &DEV),
        Err(CheckpointError::Io { .. })
    ));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn reduced_precision_weights_load_narrow_and_take_f32_activations() {
    let (dir, net, config, _) = saved(NetworkKind::EdmTeacher, "bf16");
    let ckpt = Checkpoint::load(&dir, &DEV).unwrap();
    let mut r = rng::seeded(3);
    let x = rng::randn(&mut r, (1, config.horizon, config.action_dim), &DEV).unwrap();
    let obs = rng::randn(&mut r, (1, config.teacher_unet().obs_dim), &DEV).unwrap();
    let t = Tensor::new(&[10.0f32], &DEV).unwrap();
    let full = net.forward(&x, &t, None, &obs, &mut Mode::Eval).unwrap();
    for (dtype, tol) in [(DType::F16, 1e-2), (DType::BF16, 5e-2)] {
        let half = ckpt.frozen_unet(dtype, &DEV).unwrap();
        let low = half.forward(&x, &t, None, &obs, &mut Mode::Eval).unwrap();
        assert_eq!(low.dtype(), DType::F32);
        let diff = common::max_abs_diff(&full, &low);
        assert!(diff < tol, "{dtype:?} output differs by {diff}");
        assert!(diff > 0.0, "{dtype:?} weights were not narrowed");
    }
    std::fs::remove_dir_all(dir).ok();
}
