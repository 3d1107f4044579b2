//! Training jobs on a real (small) LeRobot dataset written by the dataset writer: batches have the policy's
//! shapes, a stopped and resumed run ends bit-identical to an uninterrupted one (which keeps the checkpoints
//! of the steps asked for), and bad input is a clear error. Distillation: `distill.rs`.

mod common;

use std::path::PathBuf;

use common::jobs::*;
use policy::checkpoint::Checkpoint;
use policy::dataset::{window_spec, DemoData};
use policy::fit::{kept_checkpoint_dir, FitOptions};

#[test]
fn batches_have_the_policy_shapes_and_normalised_values() {
    let tmp = tempfile::tempdir().unwrap();
    let root = dataset(tmp.path());
    let config = tiny_config();
    let data = DemoData::load(&root, &config, &hidden()).unwrap();
    assert_eq!((data.num_episodes(), data.num_frames()), (3, 42));
    let (train, val) = data.split_validation(3);
    assert_eq!(train.num_episodes(), 2);
    assert_eq!(val.as_ref().map(|v| v.num_episodes()), Some(1));
    let normalizers = train.fit_normalizers(&window_spec(&config)).unwrap();
    let spec = window_spec(&config);
    let windows = train.windows(&spec);
    assert!(!windows.is_empty());
    let batch = train
        .batch(&spec, &windows[..5], &normalizers, &DEV)
        .unwrap();
    assert_eq!(batch.images.len(), config.n_obs_steps);
    assert_eq!(batch.images[0].len(), 2);
    assert_eq!(batch.images[0][0].dims(), &[5, 3, 16, 16]);
    assert_eq!(batch.states[1].dims(), &[5, bus::layout::STATE_DIM]);
    assert_eq!(batch.actions.dims(), &[5, 8, bus::layout::ACTION_DIM]);
    let range = |t: &candle_core::Tensor| {
        let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
        v.iter()
            .fold((f32::MAX, f32::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)))
    };
    // Min-max normalised over the training frames: inside [-1, 1], and using the range.
    let (lo, hi) = range(&batch.actions);
    assert!(
        lo >= -1.0 - 1e-5 && hi <= 1.0 + 1e-5,
        "actions in [{lo}, {hi}]"
    );
    let (lo, hi) = range(&batch.images[1][1]);
    assert!(lo >= -1.0 && hi <= 1.0 && hi > lo, "images in [{lo}, {hi}]");
}

#[test]
fn a_stopped_and_resumed_run_ends_where_the_uninterrupted_one_does() {
    let tmp = tempfile::tempdir().unwrap();
    let root = dataset(tmp.path());
    let straight = tmp.path().join("straight");
    // Saving more often and keeping the checkpoints of steps 4 and 8 changes nothing in the run.
    let keeping = FitOptions {
        checkpoint_every: 2,
        keep_every: 4,
        ..options(8)
    };
    let report = train_edm(&root, &keeping, &straight, false).unwrap();
    assert_eq!(
        report.report.validation.len(),
        3,
        "validation at 3, 6 and 8"
    );
    assert_eq!(report.validation_episodes, 1);
    let kept: Vec<PathBuf> = walk(&straight.join("steps"))
        .into_iter()
        .filter(|p| p.ends_with("config.json"))
        .collect();
    assert_eq!(kept.len(), 2, "{kept:?}");
    for step in [4, 8] {
        let dir = kept_checkpoint_dir(&straight, step);
        let ckpt = Checkpoint::load(&dir, &DEV).unwrap();
        assert_eq!(ckpt.meta.step, step as u64);
    }
    tensors_equal(
        &kept_checkpoint_dir(&straight, 8).join("model.safetensors"),
        &straight.join("model.safetensors"),
    );
    let never_saved = FitOptions {
        checkpoint_every: 2,
        keep_every: 3,
        ..options(8)
    };
    let err = train_edm(&root, &never_saved, &tmp.path().join("refused"), false).unwrap_err();
    assert!(format!("{err:#}").contains("keep every 3"), "{err:#}");

    let split = tmp.path().join("split");
    let first = FitOptions {
        stop_after: Some(5),
        ..options(8)
    };
    let part = train_edm(&root, &first, &split, false).unwrap();
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(split.join("train_state.json")).unwrap())
            .unwrap();
    assert_eq!(state["counters"]["step"], 5);
    let resumed = train_edm(&root, &options(8), &split, true).unwrap();
    // The resumed run reports the whole run: the first part's validations (and the one at its stop), then
    // its own, with the same losses as the uninterrupted run at the same steps, and both parts' time.
    let steps: Vec<usize> = resumed.report.validation.iter().map(|v| v.0).collect();
    assert_eq!(steps, [3, 5, 6, 8]);
    for (step, loss) in &report.report.validation {
        let same = resumed.report.validation.iter().find(|v| v.0 == *step);
        assert_eq!(same.map(|v| v.1), Some(*loss), "validation at step {step}");
    }
    assert!(resumed.report.seconds > part.report.seconds);
    assert_eq!(resumed.report.train_losses.len(), 4);
    tensors_equal(
        &straight.join("model.safetensors"),
        &split.join("model.safetensors"),
    );
    tensors_equal(
        &straight.join("train_state.safetensors"),
        &split.join("train_state.safetensors"),
    );

    // A resume with settings that shape the run differently is refused, naming the file.
    let other = FitOptions {
        lr: 5e-4,
        ..options(8)
    };
    let err = train_edm(&root, &other, &split, true).unwrap_err();
    assert!(format!("{err:#}").contains("train_state.json"), "{err:#}");
}

#[test]
fn bad_datasets_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let root = dataset(tmp.path());
    let config = tiny_config();

    // Image size differs from the config's.
    let mut big = config.clone();
    big.observation.image_size = 84;
    big.observation.crop_size = 76;
    let err = DemoData::load(&root, &big, &hidden()).err().unwrap();
    assert!(format!("{err:#}").contains("16x16"), "{err:#}");

    // A missing dataset.
    let err = DemoData::load(&tmp.path().join("nope"), &config, &hidden())
        .err()
        .unwrap();
    assert!(format!("{err:#}").contains("nope"), "{err:#}");

    // A truncated episode file names itself.
    let data_file = walk(&root)
        .into_iter()
        .find(|p| p.to_string_lossy().contains("data/chunk"))
        .unwrap();
    let bytes = std::fs::read(&data_file).unwrap();
    std::fs::write(&data_file, &bytes[..bytes.len() / 2]).unwrap();
    let err = DemoData::load(&root, &config, &hidden()).err().unwrap();
    let text = format!("{err:#}");
    assert!(text.contains("file-000.parquet"), "{text}");
}
