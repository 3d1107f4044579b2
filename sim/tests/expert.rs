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

/// Where the cube stands in the base frame (ahead, sideways; metres) when the expert first closes the gripper.
fn cube_in_base_frame_at_first_close(task: Task, seed: u64) -> [f64; 2] {
    let scene = sim::SceneSpec::generate(task, seed);
    let mut at_close = None;
    let outcome = run_expert_episode(task, seed, EpisodeOptions::states_only(), |r| {
        if at_close.is_none() && r.action.gripper > 0.5 {
            at_close = Some([r.state[0] as f64, r.state[1] as f64, r.state[2] as f64]);
        }
    });
    assert!(outcome.metrics.success, "seed {seed}");
    let [x, y, theta] = at_close.expect("the expert closes the gripper");
    let (dx, dy) = (scene.cube.x - x, scene.cube.y - y);
    let (s, c) = theta.sin_cos();
    [c * dx + s * dy, -s * dx + c * dy]
}

#[test]
fn cube_to_bin_demonstrations_grasp_from_a_wide_spread_of_base_stops() {
    // A policy's base stops up to 9 cm sideways of the expert's (sim::expert::stand_off_spread): the
    // demonstrations must show grasps from there, lift_cube's keep their narrow spread.
    let spread = |task| {
        let at: Vec<[f64; 2]> = (0..30)
            .map(|seed| cube_in_base_frame_at_first_close(task, seed))
            .collect();
        let range = |k: usize| {
            let v = at.iter().map(|p| p[k]);
            v.clone().fold(f64::MIN, f64::max) - v.fold(f64::MAX, f64::min)
        };
        (range(0), range(1))
    };
    let (ahead, sideways) = spread(Task::CubeToBin);
    assert!(
        ahead > 0.11 && sideways > 0.11,
        "cube_to_bin: {ahead} ahead, {sideways} sideways"
    );
    let (ahead, sideways) = spread(Task::LiftCube);
    assert!(
        ahead < 0.07 && sideways < 0.07,
        "lift_cube: {ahead} ahead, {sideways} sideways"
    );
}

/// The base's path (x, y per step) and the recorded base targets of an expert episode.
fn base_path_and_targets(
    task: Task,
    seed: u64,
    options: EpisodeOptions,
) -> (bool, Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let (mut path, mut targets) = (Vec::new(), Vec::new());
    let outcome = run_expert_episode(task, seed, options, |r| {
        path.push([r.state[0] as f64, r.state[1] as f64]);
        targets.push([r.action.base_target[0], r.action.base_target[1]]);
    });
    (outcome.metrics.success, path, targets)
}

#[test]
fn pushed_demonstrations_leave_the_expert_s_path_and_record_the_way_back() {
    // DART's demonstrations (`teleop collect --disturb-rate`): the executed commands are pushed, the
    // recorded ones are the expert's. The pushes take the robot off the recorded targets while they stand
    // (by up to 5 cm, where the clean expert stays within a millimetre), and the expert still finishes
    // nearly every scene.
    let pushed = EpisodeOptions {
        disturbance: Some(sim::disturbance::Disturbance::with_scale(0.4, 1.0)),
        ..EpisodeOptions::states_only()
    };
    // How far the base is from its recorded target once that target has stood still for 2 s (20 steps),
    // when the drive's lag is over: a push, where the clean expert is within millimetres.
    let standing_error = |path: &[[f64; 2]], targets: &[[f64; 2]]| {
        (20..path.len())
            .filter(|&k| targets[k - 20..k].iter().all(|t| *t == targets[k]))
            .map(|k| (path[k][0] - targets[k][0]).hypot(path[k][1] - targets[k][1]))
            .fold(0.0, f64::max)
    };
    let mut succeeded = 0;
    let mut pushed_off = 0;
    for seed in 1000..1010 {
        let (clean_ok, clean_path, clean_targets) =
            base_path_and_targets(Task::CubeToBin, seed, EpisodeOptions::states_only());
        let (ok, path, targets) = base_path_and_targets(Task::CubeToBin, seed, pushed);
        assert!(clean_ok, "seed {seed} without pushes");
        succeeded += ok as usize;
        let clean_error = standing_error(&clean_path, &clean_targets);
        assert!(
            clean_error < 0.002,
            "seed {seed}: {clean_error} m off without pushes"
        );
        if standing_error(&path, &targets) > 0.005 {
            pushed_off += 1;
        }
    }
    assert!(succeeded >= 9, "{succeeded}/10 pushed scenes succeeded");
    assert!(
        pushed_off >= 5,
        "the pushes moved the robot off in {pushed_off}/10"
    );
}
