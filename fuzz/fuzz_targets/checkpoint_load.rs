//! Loading a checkpoint as `policy serve` does (config.json, normalizer.json, model.safetensors, then the
//! network and the encoder built from them, then one chunk sampled) with one of its three files replaced by
//! the input: a bad file is an error, never a panic. The other two files come from a seeded `tiny` student
//! saved once at start.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use policy::checkpoint::{Checkpoint, CheckpointMeta, NetworkKind, Normalizers, FORMAT_VERSION};
use policy::config::PolicyConfig;
use policy::inference::Policy;
use policy::nn::init::SeededVarMap;
use policy::nn::observation::ObservationEncoder;
use policy::nn::ConditionalUnet1D;
use policy::normalizer::Normalizer;
use policy::sampler::{InitialNoise, SamplerKind};

const FILES: [&str; 3] = ["config.json", "normalizer.json", "model.safetensors"];

/// A directory holding a valid checkpoint, and its files' bytes.
struct Fixture {
    dir: PathBuf,
    pristine: Vec<Vec<u8>>,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dev = Device::Cpu;
        let config = PolicyConfig::preset("tiny").expect("the tiny preset");
        let meta = CheckpointMeta {
            format_version: FORMAT_VERSION,
            kind: NetworkKind::ConsistencyStudent,
            step: 0,
            seed: 0,
            config: config.clone(),
        };
        let (unet, encoder) = (VarMap::new(), VarMap::new());
        ConditionalUnet1D::new(
            &meta.unet_config(),
            SeededVarMap::builder(&unet, 1, DType::F32, &dev),
        )
        .expect("the tiny UNet");
        ObservationEncoder::new(
            &config,
            SeededVarMap::builder(&encoder, 2, DType::F32, &dev),
        )
        .expect("the tiny encoder");
        let fit = |names: &[&str]| {
            Normalizer::fit(names, &[vec![-1.0; names.len()], vec![1.0; names.len()]])
                .expect("a normaliser")
        };
        let normalizers = Normalizers {
            state: fit(&bus::layout::STATE_NAMES),
            action: fit(&bus::layout::ACTION_NAMES),
        };
        let dir =
            std::env::temp_dir().join(format!("tidybot-fuzz-checkpoint-{}", std::process::id()));
        Checkpoint::from_varmap(meta, normalizers, &unet)
            .with_encoder(&encoder)
            .save(&dir)
            .expect("saving the fixture");
        let pristine: Vec<Vec<u8>> = FILES
            .iter()
            .map(|f| std::fs::read(dir.join(f)).expect("the fixture"))
            .collect();
        write_seeds(&pristine);
        Fixture { dir, pristine }
    })
}

/// With `FUZZ_WRITE_SEEDS=DIR`, the fixture's files as seeds (selector byte + bytes): how
/// `corpus/checkpoint_load/` was made (fuzz/README.md).
fn write_seeds(files: &[Vec<u8>]) {
    let Some(dir) = std::env::var_os("FUZZ_WRITE_SEEDS") else {
        return;
    };
    let dir = PathBuf::from(dir);
    std::fs::create_dir_all(&dir).expect("the seed directory");
    for (i, bytes) in files.iter().enumerate() {
        let mut seed = vec![i as u8];
        seed.extend(bytes);
        std::fs::write(dir.join(format!("{i}-{}", FILES[i])), seed).expect("a seed");
    }
}

/// Everything `policy serve` does with a checkpoint before and at its first request.
fn load_and_sample(dir: &std::path::Path) -> anyhow::Result<()> {
    let dev = Device::Cpu;
    let ckpt = Checkpoint::load(dir, &dev)?;
    let config = &ckpt.meta.config;
    let obs = &config.observation;
    // A file may ask for any size; the fuzzer's memory limit is not what is under test.
    if obs.image_size > 128 || obs.cameras.len() > 4 || config.horizon * config.action_dim > 4096 {
        return Ok(());
    }
    let mut policy = Policy::from_checkpoint(&ckpt, DType::F32, &dev)?;
    let image = Tensor::zeros((1, 3, obs.image_size, obs.image_size), DType::F32, &dev)?;
    let images = vec![image; obs.cameras.len()];
    let state = vec![0.0; obs.state_dim];
    policy.push_frame(0.0, &images, &state)?;
    policy.push_frame(0.1, &images, &state)?;
    let sample = policy::planner::sample_config(config, InitialNoise::default());
    let chunk = policy.sample(SamplerKind::Cp1, &sample, &mut policy::rng::seeded(0))?;
    anyhow::ensure!(
        chunk.actions.len() == config.horizon,
        "a chunk of {} rows",
        chunk.actions.len()
    );
    Ok(())
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Some((&which, bytes)) = data.split_first() else {
        return;
    };
    let fixture = fixture();
    let which = which as usize % FILES.len();
    let path = fixture.dir.join(FILES[which]);
    std::fs::write(&path, bytes).expect("writing the fuzzed file");
    let _ = load_and_sample(&fixture.dir);
    std::fs::write(&path, &fixture.pristine[which]).expect("restoring the fixture");
});
