//! The daemons' controllers drive the simulated robot along the path the in-process stand-in drove it when the
//! demonstrations were recorded, so a policy trained on them sees the same motion over the bus. The arm:
//! IK, then the trajectory generator streaming one joint target per control tick, which the simulated servos
//! follow with its velocity fed forward. The base: the same braking-curve pose law, from odometry.

use arm::controller::{ArmConfig, ArmController};
use arm::driver::ArmFeedback;
use base::{BaseConfig, BaseController, BaseFeedback};
use bus::layout::ActionTargets;
use bus::time::Time;
use sim::episode::{observation_state, run_expert_episode, EpisodeOptions};
use sim::robot::{stream_velocity, RobotState};
use sim::scene::Task;
use sim::stack::{InProcessStack, TeleopCommand, TICKS_PER_STEP};
use sim::world::{World, CONTROL_DT};

/// What the daemons' drivers read from the simulated robot.
fn feedback(robot: &RobotState, time_s: f64) -> (BaseFeedback, ArmFeedback) {
    let stamp = Time::from_secs_f64(time_s);
    let base = BaseFeedback {
        stamp,
        pose: robot.base_pose,
        velocity: robot.base_velocity_in_odom(),
    };
    let arm = ArmFeedback {
        stamp,
        joints: robot.joints,
        velocities: robot.joint_velocities,
        gripper: robot.gripper,
    };
    (base, arm)
}

/// Plays `commands` (one per policy step) through the daemons' controllers, fed back every tick as the
/// daemons are; the observation state at every step.
fn through_daemon_controllers(task: Task, seed: u64, commands: &[TeleopCommand]) -> Vec<[f32; 11]> {
    let mut world = World::new(task, seed);
    let stack = InProcessStack::new();
    let mut base = BaseController::new(BaseConfig::default());
    let mut arm = ArmController::new(ArmConfig::default());
    let mut previous_targets: Option<[f64; 7]> = None;
    let mut states = Vec::new();
    for command in commands {
        states.push(observation_state(&world, &stack));
        let (base_command, arm_command) =
            ActionTargets::from_action(&command.to_action()).commands("test");
        for tick in 0..TICKS_PER_STEP {
            let robot = *world.robot();
            let (base_feedback, arm_feedback) = feedback(&robot, world.time_s());
            base.observe(&base_feedback);
            arm.observe(&arm_feedback);
            if tick == 0 {
                base.set_goal(base.check(&base_command).expect("a valid base target"));
                let (goal, _) = arm.check(&arm_command).expect("a valid arm target");
                arm.set_goal(goal);
            }
            let mut low_level = sim::robot::LowLevelCommand::hold(&robot);
            low_level.base_velocity = base.step(None);
            let (targets, gripper) = arm.step(None);
            low_level.joint_targets = targets;
            low_level.gripper = gripper;
            if let Some(previous) = previous_targets {
                // What the simulator derives from consecutive hardware commands.
                low_level.joint_velocities =
                    stream_velocity(&previous, &targets, CONTROL_DT, CONTROL_DT);
            }
            previous_targets = Some(targets);
            world.step(&low_level);
        }
    }
    states
}

/// The largest distance (mm) between two paths, over the observation-state components `axes`.
fn worst_mm(a: &[[f32; 11]], b: &[[f32; 11]], axes: std::ops::Range<usize>) -> f32 {
    a.iter()
        .zip(b)
        .map(|(a, b)| {
            let squares = axes.clone().map(|i| (a[i] - b[i]).powi(2));
            squares.sum::<f32>().sqrt() * 1e3
        })
        .fold(0.0, f32::max)
}

#[test]
fn the_daemons_controllers_reproduce_the_in_process_path() {
    for task in [Task::LiftCube, Task::CubeToBin] {
        for seed in [1001, 1002, 1003] {
            let (mut commands, mut recorded) = (Vec::new(), Vec::new());
            let options = EpisodeOptions {
                after_success_s: 1.0,
                ..EpisodeOptions::states_only()
            };
            let outcome = run_expert_episode(task, seed, options, |step| {
                commands.push(step.action);
                recorded.push(step.state);
            });
            assert!(
                outcome.metrics.success,
                "{task} seed {seed}: the expert failed"
            );
            let replayed = through_daemon_controllers(task, seed, &commands);
            // Tool in the arm's base_link: 31 mm before the simulated servos fed the stream's velocity forward
            // (they trailed it by the braking distance); base: up to 45 mm on cube_to_bin while the base
            // daemon ran its own time-optimal trajectory to each pose target.
            let (tool, base) = (
                worst_mm(&replayed, &recorded, 3..6),
                worst_mm(&replayed, &recorded, 0..2),
            );
            eprintln!("{task} seed {seed}: tool {tool:.1} mm, base {base:.1} mm");
            assert!(
                tool < 6.0,
                "{task} seed {seed}: the tool strays {tool:.1} mm"
            );
            assert!(
                base < 5.0,
                "{task} seed {seed}: the base strays {base:.1} mm"
            );
        }
    }
}
