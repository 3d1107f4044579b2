//! Same seed, same task: bit-identical states and images, in-process and across two processes.

use std::process::Command;

use sim::digest::EpisodeDigest;
use sim::stack::{InProcessStack, TICKS_PER_STEP};
use sim::world::{Camera, World};
use sim::{expert::Expert, Task};

/// 200 control ticks of the expert with both cameras rendered every policy step; the digest of it all.
fn run_200_ticks(task: Task, seed: u64) -> String {
    let mut world = World::new(task, seed);
    let mut expert = Expert::new(task, seed);
    let mut stack = InProcessStack::new();
    let mut digest = EpisodeDigest::new();
    let mut action = expert.act(&world);
    for tick in 0..200 {
        if tick % TICKS_PER_STEP == 0 {
            for camera in Camera::ALL {
                digest.add_image(&world.render(camera, 84, 84));
            }
            action = expert.act(&world);
        }
        let command = stack.command(world.robot(), &action);
        world.step(&command);
        digest.add_world(&world);
    }
    digest.hex()
}

#[test]
fn same_seed_gives_identical_states_and_images_in_process() {
    for task in Task::ALL {
        let a = run_200_ticks(task, 11);
        assert_eq!(a, run_200_ticks(task, 11), "{task}");
        assert_ne!(
            a,
            run_200_ticks(task, 12),
            "{task}: different seeds, same episode"
        );
    }
}

/// Runs the `sim` CLI with `args`, asserts it succeeded, and returns what it printed.
fn sim_cli(args: &[&str]) -> String {
    let output = Command::new(env!("CARGO_BIN_EXE_sim"))
        .args(args)
        .output()
        .expect("sim runs");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout).unwrap()
}

fn cli_digest(seed: &str) -> String {
    let stdout = sim_cli(&[
        "expert",
        "--task",
        "lift_cube",
        "--episodes",
        "2",
        "--seed",
        seed,
    ]);
    let last = stdout.lines().last().expect("a summary line");
    let summary: serde_json::Value = serde_json::from_str(last).expect("the last line is JSON");
    for key in ["task", "episodes", "successes", "success_rate", "digest"] {
        assert!(summary.get(key).is_some(), "summary lacks {key}: {last}");
    }
    assert_eq!(summary["task"], "lift_cube");
    assert_eq!(summary["episodes"], 2);
    summary["digest"].as_str().unwrap().to_string()
}

#[test]
fn two_runs_of_the_cli_give_the_same_digest() {
    let a = cli_digest("5");
    assert_eq!(a.len(), 64);
    assert_eq!(a, cli_digest("5"));
    assert_ne!(a, cli_digest("6"));
}

#[test]
fn scene_cli_prints_the_scene_each_seed_names() {
    let stdout = sim_cli(&[
        "scene",
        "--task",
        "cube_to_bin",
        "--seed",
        "5",
        "--episodes",
        "3",
    ]);
    let lines: Vec<sim::SceneSpec> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).expect("one scene per line"))
        .collect();
    assert_eq!(lines.len(), 3);
    // serde_json's default float parsing may miss the last bit, so placements compare to 1e-12 m.
    let close = |a: &sim::scene::Placement, b: &sim::scene::Placement| {
        [a.x - b.x, a.y - b.y, a.yaw - b.yaw]
            .iter()
            .all(|d| d.abs() < 1e-12)
    };
    for (k, printed) in lines.iter().enumerate() {
        let scene = sim::SceneSpec::generate(Task::CubeToBin, 5 + k as u64);
        assert_eq!((printed.task, printed.seed), (scene.task, scene.seed));
        assert!(close(&printed.cube, &scene.cube), "{printed:?}\n{scene:?}");
        assert!(close(&printed.bin, &scene.bin), "{printed:?}\n{scene:?}");
        assert!(
            close(&printed.table, &scene.table),
            "{printed:?}\n{scene:?}"
        );
    }
    assert_ne!(lines[0].cube, lines[1].cube);
}
