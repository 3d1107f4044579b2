//! The arm daemon's controller (IK, then its trajectory generator streaming one joint target per control tick)
//! drives the simulated arm along the path the in-process stand-in drove it when the demonstrations were
//! recorded: a policy trained on them sees the same motion over the bus. The base is left to the stand-in.

use arm::controller::{ArmConfig, ArmController};
use arm::driver::ArmFeedback;
use bus::layout::ActionTargets;
use bus::time::Time;
use sim::episode::{observation_state, run_expert_episode, EpisodeOptions};
use sim::robot::stream_velocity;
use sim::scene::Task;
use sim::stack::{InProcessStack, TeleopCommand, TICKS_PER_STEP};
use sim::world::{World, CONTROL_DT};

/// Plays `commands` (one per policy step) with the arm under the daemon's controller, fed back every tick
/// as the arm daemon is; the observation state at every step.
fn through_arm_controller(task: Task, seed: u64, commands: &[TeleopCommand]) -> Vec<[f32; 11]> {
    let mut world = World::new(task, seed);
    let mut stack = InProcessStack::new();
    let mut arm = ArmController::new(ArmConfig::default());
    let mut previous_targets: Option<[f64; 7]> = None;
    let mut states = Vec::new();
    for command in commands {
        states.push(observation_state(&world, &stack));
        let (_, arm_command) = ActionTargets::from_action(&command.to_action()).commands("test");
        for tick in 0..TICKS_PER_STEP {
            let robot = *world.robot();
            arm.observe(&ArmFeedback {
                stamp: Time::from_secs_f64(world.time_s()),
                joints: robot.joints,
                velocities: robot.joint_velocities,
                gripper: robot.gripper,
            });
            if tick == 0 {
                let (goal, _) = arm
                    .check(&arm_command)
                    .expect("the expert's targets are valid");
                arm.set_goal(goal);
            }
            let (targets, gripper) = arm.step(None);
            let mut low_level = stack.command(&robot, command);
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

#[test]
fn the_arm_controller_reproduces_the_in_process_tool_path() {
    for seed in [1001, 1002, 1003] {
        let (mut commands, mut recorded) = (Vec::new(), Vec::new());
        let options = EpisodeOptions {
            after_success_s: 1.0,
            ..EpisodeOptions::states_only()
        };
        let outcome = run_expert_episode(Task::LiftCube, seed, options, |step| {
            commands.push(step.action);
            recorded.push(step.state);
        });
        assert!(outcome.metrics.success, "seed {seed}: the expert failed");
        let replayed = through_arm_controller(Task::LiftCube, seed, &commands);
        let worst_mm = replayed
            .iter()
            .zip(&recorded)
            .map(|(a, b)| (3..6).map(|i| (a[i] - b[i]).powi(2)).sum::<f32>().sqrt() * 1e3)
            .fold(0.0, f32::max);
        // 31 mm before the simulated servos fed the stream's velocity forward (they trailed it by the braking
        // distance); the rest is the trajectory generator's profile against the servos' own braking curve.
        assert!(
            worst_mm < 5.0,
            "seed {seed}: the tool strays {worst_mm:.1} mm from the recorded path"
        );
    }
}
