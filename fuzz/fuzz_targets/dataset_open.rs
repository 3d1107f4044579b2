//! Opening a dataset as `replay list`, training and `teleop collect`'s append do (info.json, the tasks and
//! episodes tables, the data files, stats.json, every frame's PNGs), with one of its files replaced by the
//! input: a bad file is an error, never a panic. The rest is a two-episode dataset written once at start.
#![no_main]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use dataset::image::{decode_png, RgbImage};
use dataset::reader::Dataset;
use dataset::writer::{DatasetWriter, Episode, Frame};

const FPS: f64 = 10.0;
const SIZE: u32 = 4;

struct Fixture {
    root: PathBuf,
    /// Every file of the dataset (sorted) with its bytes.
    files: Vec<(PathBuf, Vec<u8>)>,
}

fn files_under(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("the fixture") {
        let path = entry.expect("the fixture").path();
        if path.is_dir() {
            files_under(&path, out);
        } else {
            out.push(path);
        }
    }
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let root =
            std::env::temp_dir().join(format!("tidybot-fuzz-dataset-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let mut writer =
            DatasetWriter::create_or_append(&root, FPS, (SIZE, SIZE)).expect("a dataset");
        for (e, task) in ["lift the cube", "put the cube in the bin"]
            .iter()
            .enumerate()
        {
            let frames = (0..3)
                .map(|k| {
                    let image = |c: u8| RgbImage {
                        width: SIZE,
                        height: SIZE,
                        rgb: vec![c.wrapping_mul(k as u8 + 1); (3 * SIZE * SIZE) as usize],
                    };
                    Frame {
                        state: vec![k as f32; bus::layout::STATE_NAMES.len()],
                        action: vec![e as f32; bus::layout::ACTION_NAMES.len()],
                        images: [image(10), image(200)],
                    }
                })
                .collect();
            writer
                .append(&Episode {
                    task: task.to_string(),
                    frames,
                })
                .expect("an episode");
        }
        let mut paths = Vec::new();
        files_under(&root, &mut paths);
        paths.sort();
        let files = paths
            .into_iter()
            .map(|p| {
                let bytes = std::fs::read(&p).expect("the fixture");
                (p, bytes)
            })
            .collect();
        let fixture = Fixture { root, files };
        write_seeds(&fixture);
        fixture
    })
}

/// With `FUZZ_WRITE_SEEDS=DIR`, the fixture's files as seeds (selector byte + bytes) and one frame's PNG: how
/// `corpus/dataset_open/` was made (fuzz/README.md).
fn write_seeds(fixture: &Fixture) {
    let Some(dir) = std::env::var_os("FUZZ_WRITE_SEEDS") else {
        return;
    };
    let dir = PathBuf::from(dir);
    std::fs::create_dir_all(&dir).expect("the seed directory");
    for (i, (path, bytes)) in fixture.files.iter().enumerate() {
        let mut seed = vec![i as u8];
        seed.extend(bytes);
        let name = path.file_name().unwrap().to_string_lossy();
        std::fs::write(dir.join(format!("{i}-{name}")), seed).expect("a seed");
    }
    let frame = Dataset::open(&fixture.root)
        .and_then(|d| d.load_episode(0))
        .expect("the fixture reads back");
    let mut seed = vec![fixture.files.len() as u8];
    let dataset::StoredImage::Png(png) = &frame[0].images[0] else {
        panic!("the fixture stores PNG images");
    };
    seed.extend(png);
    std::fs::write(dir.join("png"), seed).expect("a seed");
}

/// Everything a reader of the dataset does with it.
fn open_and_read(root: &Path) -> anyhow::Result<()> {
    let dataset = Dataset::open(root)?;
    for i in 0..dataset.episodes().len() {
        for frame in dataset.load_episode(i)? {
            for image in &frame.images {
                image.decode()?;
            }
        }
    }
    // An append opens it too (and may recompute the statistics from the episodes).
    DatasetWriter::create_or_append(root, FPS, (SIZE, SIZE))?;
    Ok(())
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Some((&which, bytes)) = data.split_first() else {
        return;
    };
    let fixture = fixture();
    // One more choice than there are files: the input is a PNG of a frame.
    let which = which as usize % (fixture.files.len() + 1);
    let Some((path, pristine)) = fixture.files.get(which) else {
        let _ = decode_png(bytes);
        return;
    };
    std::fs::write(path, bytes).expect("writing the fuzzed file");
    let _ = open_and_read(&fixture.root);
    std::fs::write(path, pristine).expect("restoring the fixture");
});
