//! The scripted expert solves both tasks (acceptance: >= 95 % on cube_to_bin, >= 98 % on lift_cube over 100
//! seeds). States only here; rendering does not change the dynamics, and the CLI tests cover images.

use sim::episode::{run_expert_episode, EpisodeOptions};
use sim::Task;

fn success_rate(task: Task, seeds: std::ops::Range<u64>) -> (f64, Vec<u64>) {
    let options = EpisodeOptions::states_only();
    let n = seeds.end - seeds.start;
    let failed: Vec<u64> = seeds
        .filter(|&seed| {
            !run_expert_episode(task, seed, options, |_| {})
                .metrics
                .success
        })
        .collect();
    (1.0 - failed.len() as f64 / n as f64, failed)
}

#[test]
fn expert_solves_cube_to_bin() {
    let (rate, failed) = success_rate(Task::CubeToBin, 0..100);
    assert!(rate >= 0.95, "success rate {rate}, failed seeds {failed:?}");
}

#[test]
fn expert_solves_lift_cube() {
    let (rate, failed) = success_rate(Task::LiftCube, 0..100);
    assert!(rate >= 0.98, "success rate {rate}, failed seeds {failed:?}");
}

#[test]
fn expert_episodes_carry_the_cube_and_differ_between_seeds() {
    let options = EpisodeOptions::states_only();
    let a = run_expert_episode(Task::CubeToBin, 1, options, |_| {});
    let b = run_expert_episode(Task::CubeToBin, 2, options, |_| {});
    assert!(a.metrics.success && b.metrics.success);
    assert_eq!(a.metrics.grasps, 1);
    assert_eq!(a.metrics.releases, 1);
    assert!(a.metrics.base_distance_m > 0.5, "{:?}", a.metrics);
    assert!(a.metrics.max_cube_lift_m > 0.1);
    assert_ne!(a.digest, b.digest);
}

#[test]
fn a_demonstration_can_go_on_past_success_to_finish_its_motion() {
    let cut = run_expert_episode(Task::LiftCube, 3, EpisodeOptions::states_only(), |_| {});
    let mut last_z = Vec::new();
    let options = EpisodeOptions {
        after_success_s: 1.0,
        ..EpisodeOptions::states_only()
    };
    let longer = run_expert_episode(Task::LiftCube, 3, options, |r| last_z.push(r.state[5]));
    assert!(cut.metrics.success && longer.metrics.success);
    // The same rollout up to success, then ten more 10 Hz steps.
    assert_eq!(longer.steps, cut.steps + 10);
    assert_eq!(longer.metrics.success_time_s, cut.metrics.success_time_s);
    // At success the lift is at the judge's 10 cm; the expert's goes on to 14-19 cm.
    assert!(
        cut.metrics.max_cube_lift_m < sim::task::LIFT_HEIGHT + 0.02,
        "{:?}",
        cut.metrics
    );
    assert!(
        longer.metrics.max_cube_lift_m > cut.metrics.max_cube_lift_m + 0.02,
        "{:?}",
        longer.metrics
    );
    assert!(last_z[longer.steps - 1] > last_z[cut.steps - 1]);
}

#[test]
fn a_released_cube_falls_and_settles() {
    // Grasp-free check of the dynamics: a cube dropped from 30 cm comes to rest on the floor.
    use sim::math::{Pose, Quat, Vec3};
    let mut world = sim::World::new(Task::LiftCube, 0);
    let start = world.cube_pose().translation;
    world.place_cube(Pose::from_parts(
        start + Vec3::new(0.0, 0.0, 0.3),
        Quat::from_rotation_x(0.4),
    ));
    let hold = sim::robot::LowLevelCommand::hold(world.robot());
    for _ in 0..300 {
        world.step(&hold);
    }
    let rest = world.cube_pose().translation;
    assert!(
        (rest.z - 0.025).abs() < 0.003,
        "cube rests at z = {}",
        rest.z
    );
}
