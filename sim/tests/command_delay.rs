//! `EpisodeOptions::command_delay_ticks`: each step's command reaches the simulated robot that many control
//! ticks late, as it does over the lock-stepped bus (`BUS_COMMAND_DELAY_TICKS`), and the scripted expert,
//! being closed-loop, still solves both tasks with it.

use sim::episode::{run_episode, run_expert_episode, EpisodeOptions, BUS_COMMAND_DELAY_TICKS};
use sim::stack::{InProcessStack, TeleopCommand, TICKS_PER_STEP};
use sim::Task;

/// The tool's height (m, arm base_link) at every step of an episode that commands one tool target 10 cm below
/// the starting pose from the first step on, with `delay` ticks of command delay.
fn tool_heights_reaching_down(delay: usize) -> Vec<f32> {
    let stack = InProcessStack::new();
    let mut target: Option<TeleopCommand> = None;
    let mut heights = Vec::new();
    let options = EpisodeOptions {
        command_delay_ticks: delay,
        ..EpisodeOptions::states_only()
    };
    run_episode(
        Task::LiftCube,
        3,
        options,
        |world, _| {
            let command = target.get_or_insert_with(|| {
                let mut c = stack.holding(world.robot());
                c.arm_target.position[2] -= 0.10;
                c
            });
            Some(*command)
        },
        |record| heights.push(record.state[5]),
    );
    heights
}

#[test]
fn a_delayed_command_takes_effect_that_many_ticks_later() {
    let at_once = tool_heights_reaching_down(0);
    let bus = tool_heights_reaching_down(BUS_COMMAND_DELAY_TICKS);
    let a_step_late = tool_heights_reaching_down(TICKS_PER_STEP);
    let start = at_once[0];
    assert_eq!(bus[0], start);
    assert_eq!(a_step_late[0], start);
    // A whole step of delay: the first step still holds the starting pose.
    assert!(
        (a_step_late[1] - start).abs() < 1e-3,
        "moved {:.4} m in a step of delay",
        a_step_late[1] - start
    );
    // Two ticks of ten: less of the first step left to move in, starting from rest.
    let (moved_at_once, moved_bus) = (start - at_once[1], start - bus[1]);
    assert!(moved_at_once > 0.01, "the tool moved {moved_at_once:.4} m");
    assert!(
        moved_bus < 0.9 * moved_at_once && moved_bus > 0.3 * moved_at_once,
        "first step: {moved_bus:.4} m with the delay, {moved_at_once:.4} m without"
    );
    // The same target in the end, whatever the delay.
    for heights in [&bus, &a_step_late] {
        let end = *heights.last().unwrap();
        assert!(
            (end - at_once.last().unwrap()).abs() < 1e-3,
            "ends at {end:.4} m against {:.4}",
            at_once.last().unwrap()
        );
    }
}

#[test]
fn the_expert_solves_both_tasks_with_the_bus_command_delay() {
    let delayed = EpisodeOptions {
        command_delay_ticks: BUS_COMMAND_DELAY_TICKS,
        ..EpisodeOptions::states_only()
    };
    for task in [Task::LiftCube, Task::CubeToBin] {
        for seed in 1000..1010 {
            let outcome = run_expert_episode(task, seed, delayed, |_| {});
            assert!(outcome.metrics.success, "{task} seed {seed} failed");
            // The delay changes the rollout: it is not silently ignored.
            let at_once = run_expert_episode(task, seed, EpisodeOptions::states_only(), |_| {});
            assert_ne!(outcome.digest, at_once.digest, "{task} seed {seed}");
        }
    }
}
