//! SIGKILL at 200 random instants of a process that does nothing but append episodes to a dataset (this
//! test binary again, running this same test with the child's directory in its environment). After every kill, before anything repairs it,
//! the dataset must open in our reader and in pyarrow (the LeRobot layout check), hold exactly the episodes
//! committed so far with their contents, and carry the stats.json that uninterrupted appends of those
//! episodes write (to float rounding). Once the writer has opened it again, nothing an interrupted append left
//! (staging directory, temporary files, an uncommitted data file) remains.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use dataset::{Dataset, DatasetWriter, Episode, Frame, RgbImage};

/// Where the child appends; set only for the child.
const CHILD_DIR: &str = "DATASET_KILL_CHILD_DIR";
const KILLS: usize = 200;
const FPS: f64 = 10.0;
const SIZE: (u32, u32) = (16, 12);

/// Episode `index`'s contents: every value depends on the index, so a mix-up shows.
fn episode(index: usize) -> Episode {
    let k = index as u32;
    let image = |f: usize, cam: u32| RgbImage {
        width: SIZE.0,
        height: SIZE.1,
        rgb: (0..SIZE.0 * SIZE.1 * 3)
            .map(|i| ((i * 7 + f as u32 * 13 + k * 31 + cam * 101) % 256) as u8)
            .collect(),
    };
    Episode {
        task: ["pick", "place", "lift"][index % 3].into(),
        frames: (0..3 + index % 6)
            .map(|f| Frame {
                state: (0..11)
                    .map(|i| k as f32 + f as f32 * 0.1 + i as f32 * 0.01)
                    .collect(),
                action: (0..13).map(|i| -(k as f32) - i as f32 * 0.01).collect(),
                images: [image(f, 0), image(f, 1)],
            })
            .collect(),
    }
}

/// What the child prints once it runs (its own line on stdout), before it opens the dataset.
const STARTED: &str = "dataset_kill child started";

/// The child's part: says it has started, then appends episodes to `dir` until it is killed.
fn append_until_killed(dir: &Path) -> ! {
    use std::io::Write;
    let mut out = std::io::stdout();
    writeln!(out, "{STARTED}").unwrap();
    out.flush().unwrap();
    let mut writer = DatasetWriter::create_or_append(dir, FPS, SIZE).unwrap();
    loop {
        let next = writer.info().total_episodes;
        writer.append(&episode(next)).unwrap();
    }
}

/// Reads the child's stdout up to its [`STARTED`] line (the test harness prints its own lines first).
fn wait_for_start(child: &mut std::process::Child) {
    use std::io::BufRead;
    let stdout = child.stdout.take().expect("the child's stdout is piped");
    let mut lines = std::io::BufReader::new(stdout).lines();
    let started = lines.any(|l| l.is_ok_and(|l| l.trim() == STARTED));
    assert!(started, "the child ended before it started appending");
    // Its further lines go nowhere: a reader keeps the pipe open, so the child never blocks on it.
    std::thread::spawn(move || lines.for_each(drop));
}

/// A small seeded generator for the kill instants (xorshift64*).
struct Instants(u64);

impl Instants {
    fn next_ms(&mut self, below: u64) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) % below
    }
}

/// Every path under `root`.
fn walk(root: &Path) -> Vec<PathBuf> {
    let mut paths = Vec::new();
    let mut dirs = vec![root.to_path_buf()];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                dirs.push(path.clone());
            }
            paths.push(path);
        }
    }
    paths
}

/// What an interrupted append left: staging and temporary files, and data files no committed row names.
fn leftovers(root: &Path) -> Vec<PathBuf> {
    let referenced: Vec<PathBuf> = Dataset::open(root)
        .map(|d| {
            d.episodes()
                .iter()
                .map(|e| dataset::layout::data_file(root, e.data_chunk_index, e.data_file_index))
                .collect()
        })
        .unwrap_or_default();
    walk(root)
        .into_iter()
        .filter(|p| {
            dataset::commit::is_leftover(root, p)
                || (p.starts_with(root.join("data")) && p.is_file() && !referenced.contains(p))
        })
        .collect()
}

/// Whether two stats.json agree: the same features, counts, minima and maxima, and means and deviations
/// equal to float rounding (a writer reopened takes up its sums from the JSON's means and deviations).
fn stats_differ(a: &serde_json::Value, b: &serde_json::Value) -> Option<String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            ((x - y).abs() > 1e-9 * x.abs().max(y.abs()).max(1.0))
                .then(|| format!("{x} against {y}"))
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            x.iter().zip(y).find_map(|(x, y)| stats_differ(x, y))
        }
        (Value::Object(x), Value::Object(y)) if x.len() == y.len() => {
            x.iter().find_map(|(k, v)| match y.get(k) {
                Some(w) => stats_differ(v, w).map(|d| format!("{k}: {d}")),
                None => Some(format!("{k} only on one side")),
            })
        }
        _ => (a != b).then(|| format!("{a} against {b}")),
    }
}

fn stats_json(root: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(root.join("meta/stats.json")).unwrap()).unwrap()
}

#[test]
fn every_kill_inside_an_append_leaves_a_dataset_that_opens() {
    if let Some(dir) = std::env::var_os(CHILD_DIR) {
        append_until_killed(Path::new(&dir));
    }
    let scratch = tempfile::tempdir().unwrap();
    let root = scratch.path().join("killed");
    // The same episodes appended without interruption, as far as the killed dataset has committed.
    let clean_root = scratch.path().join("clean");
    let mut clean = DatasetWriter::create_or_append(&clean_root, FPS, SIZE).unwrap();
    let mut pyarrow =
        replay::verify::PyarrowChecker::start(&replay::verify::default_python()).unwrap();
    let mut instants = Instants(0x5EED_0FC0_FFEE);
    let (mut committed, mut traces) = (0, 0);
    for kill in 0..KILLS {
        let mut child = Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "every_kill_inside_an_append_leaves_a_dataset_that_opens",
                "--nocapture",
            ])
            .env(CHILD_DIR, &root)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // The instants count from the child's start, not its spawn: starting a test binary takes from a few
        // to a hundred milliseconds as the machine is loaded, the open and the appends (about 15 ms each,
        // meta/episodes with its ~50 statistics columns most of one) are what the kills must fall among.
        wait_for_start(&mut child);
        std::thread::sleep(Duration::from_millis(instants.next_ms(80)));
        child.kill().unwrap(); // SIGKILL
        let status = child.wait().unwrap();
        assert!(
            status.code().is_none(),
            "kill {kill}: the child ended by itself: {status}"
        );
        if !root.join("meta/info.json").exists() {
            continue; // killed before its first commit
        }
        if !leftovers(&root).is_empty() {
            traces += 1;
        }
        let dataset = Dataset::open(&root)
            .unwrap_or_else(|e| panic!("kill {kill}: our reader refuses the dataset: {e:#}"));
        let now = dataset.episodes().len();
        assert!(
            now >= committed,
            "kill {kill}: episodes went from {committed} to {now}"
        );
        for i in committed..now {
            clean.append(&episode(i)).unwrap();
            let frames = dataset.load_episode(i).unwrap();
            let expected = episode(i);
            assert_eq!(
                frames.len(),
                expected.frames.len(),
                "kill {kill}: episode {i}"
            );
            assert_eq!(
                frames[0].state, expected.frames[0].state,
                "kill {kill}: episode {i}"
            );
        }
        committed = now;
        pyarrow
            .check(&root)
            .unwrap_or_else(|e| panic!("kill {kill}: {e:#}"));
        if let Some(d) = stats_differ(&stats_json(&root), &stats_json(&clean_root)) {
            panic!(
                "kill {kill}: stats.json is not that of the {committed} committed episodes: {d}"
            );
        }
    }
    eprintln!(
        "{KILLS} kills: {committed} episodes committed, {traces} kills left an append's traces behind"
    );
    assert!(committed >= 20, "only {committed} episodes in {KILLS} runs");
    // Were the kills inside appends? Those that left traces certainly were.
    assert!(
        traces >= KILLS / 5,
        "only {traces} of {KILLS} kills caught an append midway"
    );
    // The writer opening it clears every trace, and the next append goes on from the committed episodes.
    let mut writer = DatasetWriter::create_or_append(&root, FPS, SIZE).unwrap();
    assert_eq!(leftovers(&root), Vec::<PathBuf>::new());
    assert_eq!(writer.append(&episode(committed)).unwrap(), committed);
    clean.append(&episode(committed)).unwrap();
    assert_eq!(
        stats_differ(&stats_json(&root), &stats_json(&clean_root)),
        None
    );
    pyarrow.check(&root).unwrap();
}
