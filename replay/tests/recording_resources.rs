//! A recorder runs for hours, one `.rrd` per episode: making and finishing a recording must give back
//! everything it took. rerun 0.36 leaked a thread and about 150 KB with every blueprint it made (an
//! in-memory recording kept alive by its own sink); a recorder had 781 threads after 15 minutes of soak.
//! Its per-thread clock kept the time of every recording a thread had logged to (640 bytes each). Here, in
//! a process of its own: 60 recordings after the first 10 leave the thread count as it was, the heap (as
//! counted by this test's allocator) within 200 bytes per recording and the resident memory within a few
//! megabytes.

use std::alloc::System;

use dataset::RgbImage;
use replay::rrd::robot::RobotConfiguration;
use replay::rrd::EpisodeRecorder;

/// Counts the heap: a leak of a kilobyte per recording shows in the bytes in use where the resident memory
/// (pages, arenas) cannot tell it.
#[global_allocator]
static ALLOCATOR: &stats_alloc::StatsAlloc<System> = &stats_alloc::INSTRUMENTED_SYSTEM;

/// Heap bytes in use now, as the allocator counted them (a reallocation's growth or shrinkage is counted
/// among the bytes allocated or deallocated).
fn live_heap_bytes() -> i64 {
    let s = ALLOCATOR.stats();
    s.bytes_allocated as i64 - s.bytes_deallocated as i64
}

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
        // Every kind of row the recorder writes: the scene, events, the policy's chunks and the steps.
        recorder
            .scene(&sim::SceneSpec::generate(
                sim::Task::LiftCube,
                episode.into(),
            ))
            .unwrap();
        recorder.event(0, 0.0, "start").unwrap();
        for step in 0..20 {
            let t = step as f64 * 0.1;
            let chunk = vec![vec![0.25_f32; 13]; 16];
            recorder.chunk(step, t, &chunk, 0.004).unwrap();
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
    let heap = live_heap_bytes();
    record_episodes(dir.path(), 10..70);
    let (threads_after, rss_after_kb) = threads_and_rss();
    let heap_after = live_heap_bytes();
    let heap_per_recording = (heap_after - heap) as f64 / 60.0;
    eprintln!("heap in use: {heap} bytes after 10 recordings, {heap_after} after 70: {heap_per_recording:.0} bytes per recording");
    eprintln!(
        "after 10 recordings: {threads} threads, {rss_kb} kB; after 70: {threads_after} threads, \
         {rss_after_kb} kB"
    );
    assert!(
        threads_after <= threads + 1,
        "threads went from {threads} to {threads_after} over 60 recordings"
    );
    // The SDK's per-thread clock kept about 640 bytes for each recording ever logged to (`rrd::timed`).
    assert!(
        heap_per_recording < 200.0,
        "{heap_per_recording:.0} bytes of heap kept per recording"
    );
    assert!(
        rss_after_kb < rss_kb + 5_000,
        "resident memory went from {rss_kb} to {rss_after_kb} kB over 60 recordings"
    );
}
