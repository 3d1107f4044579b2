//! `teleop collect --expert` as a process: a dataset that pyarrow accepts, appends, a SIGTERM that stops it
//! after the episode in progress, and a SIGKILL mid-run that leaves every earlier episode intact and the
//! totals consistent.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const TELEOP: &str = env!("CARGO_BIN_EXE_teleop");

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("teleop-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn collect(out: &Path, episodes: u32, seed: u32) -> serde_json::Value {
    collect_with(out, episodes, seed, &[])
}

fn collect_with(out: &Path, episodes: u32, seed: u32, extra: &[&str]) -> serde_json::Value {
    let output = Command::new(TELEOP)
        .args(["collect", "--expert", "--task", "lift_cube"])
        .args([
            "--episodes",
            &episodes.to_string(),
            "--seed",
            &seed.to_string(),
        ])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .expect("teleop runs");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let stdout = String::from_utf8(output.stdout).unwrap();
    serde_json::from_str(stdout.lines().last().expect("a summary")).unwrap()
}

fn verify(out: &Path) -> (usize, usize) {
    replay::verify::with_pyarrow(out, &replay::verify::default_python()).unwrap();
    replay::verify::with_our_reader(out).unwrap()
}

#[test]
fn expert_demonstrations_fill_and_extend_a_lerobot_dataset() {
    let out = scratch("collect");
    let first = collect(&out, 2, 0);
    assert_eq!(first["collected"], 2);
    let more = collect(&out, 1, 2);
    assert_eq!(more["total_episodes"], 3);
    let (episodes, frames) = verify(&out);
    assert_eq!(episodes, 3);
    assert_eq!(frames as u64, more["total_frames"].as_u64().unwrap());
    // Every kept episode has its recording, which the official rerun CLI opens.
    let rerun = replay::verify::default_rerun();
    for i in 0..3 {
        let rrd = out.join(format!("rrd/episode_{i:06}.rrd"));
        let listing = replay::verify::rrd_with_rerun_cli(&rrd, &rerun).unwrap();
        for needle in [
            "camera/base",
            "camera/wrist",
            "state/base_x",
            "action/gripper",
            "world/tool_path",
            "events",
            "step: ",
            "robot_time: ",
        ] {
            assert!(
                listing.contains(needle),
                "{}: no `{needle}` in\n{listing}",
                rrd.display()
            );
        }
    }
    // The recorded actions are the expert's teleop commands: the gripper closes in every episode.
    let d = dataset::Dataset::open(&out).unwrap();
    for i in 0..3 {
        let frames = d.load_episode(i).unwrap();
        assert!(
            frames.iter().any(|f| f.action[12] > 0.9),
            "episode {i} never closes the gripper"
        );
    }
    // Each demonstration goes on 1 s (10 frames) past success by default, so the lift is seen to its end.
    let cut = scratch("collect-cut");
    collect_with(&cut, 1, 0, &["--after-success-s", "0"]);
    let cut_frames = dataset::Dataset::open(&cut)
        .unwrap()
        .load_episode(0)
        .unwrap();
    assert_eq!(d.load_episode(0).unwrap().len(), cut_frames.len() + 10);
    let refused = Command::new(TELEOP)
        .args(["collect", "--expert", "--after-success-s=-1", "--out"])
        .arg(scratch("collect-refused"))
        .output()
        .unwrap();
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--after-success-s"));
    std::fs::remove_dir_all(&out).ok();
    std::fs::remove_dir_all(&cut).ok();
}

#[test]
fn disturbed_collection_pushes_the_robot_and_records_the_expert_s_commands() {
    let (clean, pushed) = (scratch("collect-clean"), scratch("collect-pushed"));
    collect(&clean, 1, 4);
    let summary = collect_with(
        &pushed,
        1,
        4,
        &["--disturb-rate", "1.0", "--disturb-scale", "1.5"],
    );
    assert_eq!(summary["collected"], 1, "{summary}");
    verify(&pushed);
    // (state, action) of each frame.
    let load = |root: &Path| -> Vec<(Vec<f32>, Vec<f32>)> {
        let frames = dataset::Dataset::open(root)
            .unwrap()
            .load_episode(0)
            .unwrap();
        frames.into_iter().map(|f| (f.state, f.action)).collect()
    };
    let (a, b) = (load(&clean), load(&pushed));
    // The same scene and expert: the pushes show in the observed tool path, which the clean run never
    // leaves by more than millimetres from its recorded target once that target stands still.
    let tool_gap = |frames: &[(Vec<f32>, Vec<f32>)]| {
        frames
            .windows(2)
            .filter(|w| w[0].1[3..6] == w[1].1[3..6])
            .map(|w| {
                let (state, action) = &w[1];
                (0..3)
                    .map(|i| (state[3 + i] - action[3 + i]).powi(2))
                    .sum::<f32>()
                    .sqrt()
            })
            .fold(0.0, f32::max)
    };
    assert!(
        tool_gap(&b) > tool_gap(&a) + 0.005,
        "pushed {} against clean {}",
        tool_gap(&b),
        tool_gap(&a)
    );
    for bad in ["--disturb-rate=-1", "--disturb-scale=NaN"] {
        let refused = Command::new(TELEOP)
            .args(["collect", "--expert", bad, "--out"])
            .arg(scratch("collect-refused-disturb"))
            .output()
            .unwrap();
        let says = String::from_utf8_lossy(&refused.stderr);
        assert!(
            !refused.status.success() && says.contains("--disturb"),
            "{bad}: {says}"
        );
    }
    std::fs::remove_dir_all(&clean).ok();
    std::fs::remove_dir_all(&pushed).ok();
}

/// The number of episodes `meta/info.json` commits to (0 before the first).
fn committed(out: &Path) -> u64 {
    std::fs::read(out.join("meta/info.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .and_then(|v| v["total_episodes"].as_u64())
        .unwrap_or(0)
}

/// Starts a 500-episode collection into `out` and returns once it has committed `episodes` episodes (or a
/// minute has passed).
fn long_collection(out: &Path, stdout: Stdio, episodes: u64) -> std::process::Child {
    let child = Command::new(TELEOP)
        .args([
            "collect",
            "--expert",
            "--task",
            "lift_cube",
            "--episodes",
            "500",
        ])
        .arg("--out")
        .arg(out)
        .stdout(stdout)
        .stderr(Stdio::null())
        .spawn()
        .expect("teleop runs");
    let deadline = Instant::now() + Duration::from_secs(60);
    while committed(out) < episodes && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    child
}

#[test]
fn sigterm_stops_collection_after_the_episode_in_progress() {
    let out = scratch("sigterm");
    let child = long_collection(&out, Stdio::piped(), 2);
    let at_signal = committed(&out);
    let sent = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let output = child.wait_with_output().unwrap();
    assert!(
        output.status.success(),
        "SIGTERM is a clean stop: {:?}",
        output.status
    );
    let stdout = String::from_utf8(output.stdout).unwrap();
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(summary["stopped"], true, "{summary}");
    let total = summary["total_episodes"].as_u64().unwrap();
    // The episode in progress when the signal came was finished and kept, and no other was begun.
    assert!(
        (at_signal..=at_signal + 1).contains(&total),
        "{at_signal} committed at the signal: {summary}"
    );
    assert_eq!(summary["collected"], total, "{summary}");
    let (episodes, _) = verify(&out);
    assert_eq!(episodes as u64, total);
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn sigkill_mid_collection_keeps_every_finished_episode() {
    let out = scratch("sigkill");
    let mut child = long_collection(&out, Stdio::null(), 3);
    let committed = || committed(&out);
    // Somewhere inside the next episode (or its writes).
    std::thread::sleep(Duration::from_millis(37));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(committed() >= 3, "the collector never committed 3 episodes");
    let (episodes, frames) = verify(&out);
    assert!((3..500).contains(&episodes));
    // Recordings of finished episodes are complete; the interrupted one left no file under a final name.
    let rerun = replay::verify::default_rerun();
    for i in 0..episodes {
        replay::verify::rrd_with_rerun_cli(&out.join(format!("rrd/episode_{i:06}.rrd")), &rerun)
            .unwrap();
    }
    assert!(!out.join(format!("rrd/episode_{episodes:06}.rrd")).exists());
    let d = dataset::Dataset::open(&out).unwrap();
    assert_eq!(d.num_frames(), frames);
    // And it goes on from there.
    let resumed = collect(&out, 1, 1000);
    assert_eq!(
        resumed["total_episodes"].as_u64().unwrap() as usize,
        episodes + 1
    );
    verify(&out);
    std::fs::remove_dir_all(&out).ok();
}
