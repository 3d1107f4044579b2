//! A recorder runs for hours, one `.rrd` per episode: making and finishing a recording must give back
//! everything it took. rerun 0.36 leaked a thread and about 150 KB with every blueprint it made (an
//! in-memory recording kept alive by its own sink); a recorder had 781 threads after 15 minutes of soak.
//! Here, in a process of its own: 60 recordings after the first 10 leave the thread count as it was and the
//! resident memory within a few megabytes.

use dataset::RgbImage;
use replay::rrd::robot::RobotConfiguration;
use replay::rrd::EpisodeRecorder;

/// This process's (threads, resident kB) from /proc.
fn threads_and_rss() -> (usize, u64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let field = |name: &str| -> u64 {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap()
    };
    (field("Threads:") as usize, field("VmRSS:"))
}

fn record_episodes(dir: &std::path::Path, range: std::ops::Range<u32>) {
    let image = RgbImage {
        width: 84,
        height: 84,
        rgb: vec![90; 84 * 84 * 3],
    };
    for episode in range {
        let mut recorder = EpisodeRecorder::create(dir, &format!("episode{episode}")).unwrap();
        for step in 0..20 {
            let t = step as f64 * 0.1;
            recorder
                .step(step, t, [&image, &image], &[0.5; 11], &[0.5; 11])
                .unwrap();
            let at = RobotConfiguration {
                base_pose: [t * 0.1, 0.0, 0.0],
                arm: [0.1 * t; 7],
                gripper: 0.0,
            };
            recorder.robot(step, t, &at).unwrap();
        }
        let path = dir.join(format!("episode{episode}.rrd"));
        recorder.finish(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
    }
}

#[test]
fn recordings_made_one_after_another_give_back_their_threads_and_memory() {
    let dir = tempfile::tempdir().unwrap();
    record_episodes(dir.path(), 0..10);
    let (threads, rss_kb) = threads_and_rss();
    record_episodes(dir.path(), 10..70);
    let (threads_after, rss_after_kb) = threads_and_rss();
    eprintln!(
        "after 10 recordings: {threads} threads, {rss_kb} kB; after 70: {threads_after} threads, \
         {rss_after_kb} kB"
    );
    assert!(
        threads_after <= threads + 1,
        "threads went from {threads} to {threads_after} over 60 recordings"
    );
    assert!(
        rss_after_kb < rss_kb + 5_000,
        "resident memory went from {rss_kb} to {rss_after_kb} kB over 60 recordings"
    );
}
