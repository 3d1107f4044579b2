//! A dataset we wrote (`teleop collect`, the CLI users run), read by the real `lerobot` package (0.4.4 from
//! PyPI, offline, in the venv `scripts/setup-lerobot.sh` keeps outside the clone): the same frames and
//! episodes as our reader, every feature's shape and dtype, the task as its instruction text (LeRobot reads
//! it from the pandas index of `meta/tasks.parquet`; it used to come back as `0`), and the training windows
//! a Diffusion Policy config asks for (state at -0.1 s and 0, 16 action rows) equal to our own frames.

mod common;

use std::path::Path;
use std::process::Command;

/// The lerobot venv's python.
fn lerobot_python() -> String {
    common::venv_python("lerobot")
}

/// Runs `tests/python/SCRIPT ARGS...` with the lerobot venv's python; the JSON object it prints last.
fn lerobot(script: &str, args: &[&std::ffi::OsStr]) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python")
        .join(script);
    let out = Command::new(lerobot_python())
        .arg(&script)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}:\n{}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    serde_json::from_str(stdout.lines().last().unwrap()).unwrap()
}

#[test]
fn lerobot_reads_our_dataset_with_its_task_text_and_training_windows() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("demos");
    common::collect_expert("lift_cube", 1000, 2, &data);
    let ours = dataset::Dataset::open(&data).unwrap();
    // A frame of the second episode with a whole window around it (no padding either side).
    let first = ours.episodes()[0].length as usize;
    let frame = first + 5;

    let read = lerobot(
        "lerobot_reads.py",
        &[data.as_os_str(), frame.to_string().as_ref()],
    );

    assert_eq!(read["frames"], ours.num_frames(), "{read}");
    assert_eq!(read["episodes"], ours.episodes().len());
    let lengths: Vec<i64> = ours.episodes().iter().map(|e| e.length).collect();
    assert_eq!(read["episode_lengths"], serde_json::json!(lengths));
    // The instruction, as text.
    assert_eq!(read["task_type"], "str");
    assert_eq!(read["tasks"], serde_json::json!(ours.tasks()));
    assert!(!ours.tasks()[0].is_empty() && ours.tasks()[0] != "0");
    let features = &read["features"];
    for (name, shape) in [
        ("observation.state", serde_json::json!([11])),
        ("action", serde_json::json!([13])),
        ("observation.images.base", serde_json::json!([3, 84, 84])),
        ("observation.images.wrist", serde_json::json!([3, 84, 84])),
    ] {
        assert_eq!(features[name]["shape"], shape, "{name}: {features}");
        assert_eq!(features[name]["dtype"], "float32", "{name}: {features}");
    }

    // The window at `frame` holds our frames frame-1, frame (state) and frame..frame+16 (action).
    let episode = ours.load_episode(1).unwrap();
    let k = frame - first;
    let window = &read["window"];
    let close = |got: &serde_json::Value, want: &[f32], what: &str| {
        let got: Vec<f64> = got
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(got.len(), want.len(), "{what}");
        for (g, w) in got.iter().zip(want) {
            assert!(
                (g - *w as f64).abs() < 1e-6,
                "{what}: {got:?} against {want:?}"
            );
        }
    };
    for (row, j) in [k - 1, k].into_iter().enumerate() {
        close(&window["state"][row], &episode[j].state, "state row");
    }
    for row in 0..16 {
        close(
            &window["action"][row],
            &episode[k + row].action,
            "action row",
        );
    }
    assert_eq!(window["state_is_pad"], serde_json::json!([false, false]));
    assert_eq!(window["action_is_pad"], serde_json::json!(vec![false; 16]));
}

/// How far our image may be from what LeRobot decoded, in 8-bit levels: (mean over pixels, any pixel).
/// PNG is lossless; a video is decoded by two decoders (ours GStreamer's, LeRobot's torchcodec on FFmpeg)
/// whose YUV-to-RGB conversions round differently.
fn image_tolerance(storage: &str) -> (f64, u8) {
    match storage {
        "image" => (0.0, 0),
        _ => (2.0, 12),
    }
}

/// LeRobot writes a dataset with its cameras as `storage` (image, av1 or h264); `replay verify` passes, our
/// reader gives the values and images LeRobot reads back, and `policy train` trains on it.
fn a_dataset_lerobot_wrote_is_read_alike(storage: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let (data, decoded) = (tmp.path().join("written"), tmp.path().join("decoded"));
    let theirs = lerobot(
        "lerobot_writes.py",
        &[data.as_os_str(), storage.as_ref(), decoded.as_os_str()],
    );

    // `replay verify` (our reader and the pyarrow layout check) as a user runs it.
    let (ok, verified) = common::Proc::spawn(
        &common::binary("replay"),
        &["verify", data.to_str().unwrap()],
    )
    .finish(std::time::Duration::from_secs(120));
    assert!(ok, "replay verify refused LeRobot's dataset: {verified}");
    assert_eq!(verified["frames"], theirs["frames"], "{verified}");

    // Our reader sees what LeRobot reads: the same values at the same frames, the task as text.
    let ours = dataset::Dataset::open(&data).unwrap();
    assert_eq!(
        ours.episodes().len() as u64,
        theirs["episodes"].as_u64().unwrap()
    );
    assert_eq!(ours.tasks(), ["lift the cube"]);
    let (mean_limit, max_limit) = image_tolerance(storage);
    for (index, read) in theirs["read"].as_object().unwrap() {
        let episode = read["episode_index"].as_u64().unwrap() as usize;
        let frame = read["frame_index"].as_u64().unwrap() as usize;
        let stored = &ours.load_episode(episode).unwrap()[frame];
        assert_eq!(stored.index.to_string(), *index);
        for (name, values) in [("state", &stored.state), ("action", &stored.action)] {
            let got: Vec<f32> = read[name]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap() as f32)
                .collect();
            assert_eq!(&got, values, "{name} at frame {index}");
        }
        for (camera, image) in ["base", "wrist"].iter().zip(&stored.images) {
            let ours = image.decode().unwrap().rgb;
            let lerobot = std::fs::read(decoded.join(format!("{index}_{camera}.rgb"))).unwrap();
            assert_eq!(ours.len(), lerobot.len(), "{camera} at {index}");
            let diffs: Vec<u8> = ours
                .iter()
                .zip(&lerobot)
                .map(|(a, b)| a.abs_diff(*b))
                .collect();
            let mean = diffs.iter().map(|&d| d as f64).sum::<f64>() / diffs.len() as f64;
            let max = *diffs.iter().max().unwrap();
            assert!(
                mean <= mean_limit && max <= max_limit,
                "{storage}: {camera} at {index} is {mean:.3} levels off on average, {max} at most"
            );
        }
    }

    if storage != "image" {
        // Our episodes are PNG images: appending them to a video dataset is refused, not mixed in.
        let refused = dataset::DatasetWriter::create_or_append(&data, 10.0, (84, 84))
            .err()
            .expect("an append to a video dataset is refused");
        assert!(refused.to_string().contains("video"), "{refused}");
    }

    // And `policy train` learns from it for a few steps.
    let run = tmp.path().join("run");
    let status = common::command(&common::binary("policy"))
        .args(["train", "--config", "lite", "--method", "edm", "--dataset"])
        .arg(&data)
        .arg("--out")
        .arg(&run)
        .args(["--steps", "2", "--batch-size", "2", "--warmup-steps", "1"])
        .args(["--validation-every-kth-episode", "0"])
        .status()
        .unwrap();
    assert!(
        status.success(),
        "policy train on LeRobot's {storage} dataset: {status}"
    );
    assert!(run.join("model.safetensors").is_file());
}

#[test]
fn lerobots_dataset_tools_keep_our_statistics_when_deleting_an_episode() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, kept) = (tmp.path().join("demos"), tmp.path().join("kept"));
    common::collect_expert("lift_cube", 1100, 3, &data);
    let ours = dataset::Dataset::open(&data).unwrap();
    let edited = lerobot(
        "lerobot_deletes.py",
        &[data.as_os_str(), kept.as_os_str(), "1".as_ref()],
    );
    let rows = ours.episodes();
    let kept_frames = rows[0].length + rows[2].length;
    assert_eq!(edited["episodes"], 2, "{edited}");
    assert_eq!(edited["frames"], kept_frames);

    // LeRobot aggregates the kept episodes' own statistics; ours merged from the same two agree.
    let mut expected = dataset::stats::Stats::default();
    for i in [0, 2] {
        expected.merge(&dataset::stats::Stats::from_json(
            rows[i].stats.as_ref().unwrap(),
        ));
    }
    let expected = expected.to_json();
    let stats = &edited["stats"];
    for feature in ["observation.state", "action", "observation.images.wrist"] {
        let (got, want) = (&stats[feature], &expected[feature]);
        assert_eq!(got["count"], serde_json::json!(want.count), "{feature}");
        for (name, want) in [("min", &want.min), ("max", &want.max), ("mean", &want.mean)] {
            let flat = dataset::stats::flat_values;
            let (g, w) = (flat(&got[name]), flat(want));
            assert_eq!(g.len(), w.len(), "{feature} {name}");
            for (a, b) in g.iter().zip(&w) {
                assert!(
                    (a - b).abs() < 1e-6,
                    "{feature} {name}: {g:?} against {w:?}"
                );
            }
        }
    }

    // And what LeRobot wrote is a dataset `replay verify` passes (its statistics included).
    let (ok, verified) = common::Proc::spawn(
        &common::binary("replay"),
        &["verify", kept.to_str().unwrap()],
    )
    .finish(std::time::Duration::from_secs(120));
    assert!(ok, "replay verify of LeRobot's edit: {verified}");
    assert_eq!(verified["frames"], kept_frames);
}

#[test]
fn a_dataset_lerobot_wrote_with_images_is_verified_read_alike_and_trained_on() {
    a_dataset_lerobot_wrote_is_read_alike("image");
}

#[test]
fn a_dataset_lerobot_wrote_with_av1_video_is_verified_read_alike_and_trained_on() {
    a_dataset_lerobot_wrote_is_read_alike("av1");
}

#[test]
fn a_dataset_lerobot_wrote_with_h264_video_is_verified_read_alike_and_trained_on() {
    a_dataset_lerobot_wrote_is_read_alike("h264");
}
