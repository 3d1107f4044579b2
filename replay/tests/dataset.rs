//! The dataset writer and reader: round trips, appends, an interrupted append, corrupt files, and the
//! independent pyarrow check of the LeRobot v3 layout.

use std::path::PathBuf;

use dataset::windows::WindowSpec;
use dataset::{Dataset, DatasetWriter, Episode, Frame, RgbImage};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("replay-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A synthetic episode: every number and pixel depends on (seed, frame), so mix-ups show.
fn episode(seed: u32, len: usize, task: &str) -> Episode {
    let image = |k: usize, cam: u32| RgbImage {
        width: 16,
        height: 12,
        rgb: (0..16 * 12 * 3)
            .map(|i| ((i as u32 * 7 + k as u32 * 13 + seed * 31 + cam * 101) % 256) as u8)
            .collect(),
    };
    Episode {
        task: task.into(),
        frames: (0..len)
            .map(|k| Frame {
                state: (0..11)
                    .map(|i| seed as f32 + k as f32 * 0.1 + i as f32 * 0.01)
                    .collect(),
                action: (0..13)
                    .map(|i| -(seed as f32) - k as f32 * 0.1 - i as f32 * 0.01)
                    .collect(),
                images: [image(k, 0), image(k, 1)],
            })
            .collect(),
    }
}

#[test]
fn episodes_round_trip_and_append_across_reopen() {
    let root = scratch("roundtrip");
    let written = [
        episode(1, 20, "pick"),
        episode(2, 9, "place"),
        episode(3, 14, "pick"),
    ];
    {
        let mut w = DatasetWriter::create_or_append(&root, 10.0, (16, 12)).unwrap();
        assert_eq!(w.append(&written[0]).unwrap(), 0);
        assert_eq!(w.append(&written[1]).unwrap(), 1);
    }
    // Reopened: appending continues the indices.
    let mut w = DatasetWriter::create_or_append(&root, 10.0, (16, 12)).unwrap();
    assert_eq!(w.append(&written[2]).unwrap(), 2);
    assert!(
        DatasetWriter::create_or_append(&root, 30.0, (16, 12)).is_err(),
        "fps mismatch accepted"
    );

    let d = Dataset::open(&root).unwrap();
    assert_eq!(d.episodes().len(), 3);
    assert_eq!(d.num_frames(), 43);
    assert_eq!(d.tasks(), ["pick", "place"]);
    for (i, e) in written.iter().enumerate() {
        let frames = d.load_episode(i).unwrap();
        assert_eq!(frames.len(), e.frames.len());
        for (stored, original) in frames.iter().zip(&e.frames) {
            assert_eq!(stored.state, original.state);
            assert_eq!(stored.action, original.action);
            assert_eq!(stored.images[1].decode().unwrap(), original.images[1]);
        }
        assert_eq!(frames[0].task_index, if e.task == "pick" { 0 } else { 1 });
    }
    let spec = WindowSpec::default();
    assert_eq!(spec.starts(20).count(), 13);
    let report = replay::verify::with_pyarrow(&root, &replay::verify::default_python()).unwrap();
    assert_eq!(report["episodes"], 3);
    assert_eq!(report["frames"], 43);
    std::fs::remove_dir_all(&root).ok();
}

#[test]
fn an_append_cut_short_before_its_commit_is_invisible_and_overwritten() {
    let root = scratch("interrupted");
    let mut w = DatasetWriter::create_or_append(&root, 10.0, (16, 12)).unwrap();
    w.append(&episode(1, 10, "pick")).unwrap();
    let committed = std::fs::read(root.join("meta/info.json")).unwrap();
    w.append(&episode(2, 12, "pick")).unwrap();
    // A crash just before the commit: everything of episode 1 written except info.json.
    std::fs::write(root.join("meta/info.json"), &committed).unwrap();
    let d = Dataset::open(&root).unwrap();
    assert_eq!((d.episodes().len(), d.num_frames()), (1, 10));
    // The next append takes index 1 again and leaves a consistent dataset.
    let mut w = DatasetWriter::create_or_append(&root, 10.0, (16, 12)).unwrap();
    assert_eq!(w.append(&episode(3, 8, "pick")).unwrap(), 1);
    let d = Dataset::open(&root).unwrap();
    assert_eq!(d.load_episode(1).unwrap()[0].state[0], 3.0);
    replay::verify::with_pyarrow(&root, &replay::verify::default_python()).unwrap();
    // stats.json counted the episode that never committed; it now says what appends of the committed
    // episodes alone write, byte for byte.
    let clean = scratch("interrupted-clean");
    let mut w = DatasetWriter::create_or_append(&clean, 10.0, (16, 12)).unwrap();
    w.append(&episode(1, 10, "pick")).unwrap();
    w.append(&episode(3, 8, "pick")).unwrap();
    assert_eq!(
        std::fs::read(root.join("meta/stats.json")).unwrap(),
        std::fs::read(clean.join("meta/stats.json")).unwrap(),
        "stats.json still counts the interrupted append"
    );
    std::fs::remove_dir_all(&root).ok();
    std::fs::remove_dir_all(&clean).ok();
}

#[test]
fn corrupt_files_are_clear_errors() {
    let root = scratch("corrupt");
    assert!(Dataset::open(&root).is_err(), "a missing dataset opened");
    let mut w = DatasetWriter::create_or_append(&root, 10.0, (16, 12)).unwrap();
    w.append(&episode(1, 10, "pick")).unwrap();
    let mut bad = episode(2, 3, "pick");
    bad.frames[1].state[4] = f32::NAN;
    assert!(w.append(&bad).is_err(), "a NaN state was recorded");
    bad.frames[1].state[4] = 0.0;
    bad.frames[2].images[0].width = 8;
    assert!(w.append(&bad).is_err(), "a wrong image size was recorded");
    assert_eq!(
        Dataset::open(&root).unwrap().episodes().len(),
        1,
        "a refused episode left traces"
    );

    let data = root.join("data/chunk-000/file-000.parquet");
    let bytes = std::fs::read(&data).unwrap();
    std::fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
    let err = Dataset::open(&root).unwrap().load_episode(0).unwrap_err();
    assert!(format!("{err:#}").contains("file-000.parquet"), "{err:#}");
    std::fs::write(root.join("meta/info.json"), b"{\"codebase_version\": ").unwrap();
    let err = Dataset::open(&root)
        .err()
        .expect("a truncated info.json opened");
    assert!(format!("{err:#}").contains("info.json"), "{err:#}");
    std::fs::remove_dir_all(&root).ok();
}
