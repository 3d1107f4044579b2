//! Whatever the command stream (random, huge, NaN), the simulated robot stays within its limits.

use proptest::prelude::*;
use sim::robot::{LowLevelCommand, RobotLimits, RobotState};

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -4.0..4.0f64,
        1 => Just(f64::NAN),
        1 => prop_oneof![Just(1e9), Just(-1e9), Just(f64::INFINITY)],
    ]
}

fn command() -> impl Strategy<Value = LowLevelCommand> {
    (
        proptest::array::uniform3(value()),
        proptest::array::uniform7(value()),
        proptest::array::uniform7(value()),
        value(),
    )
        .prop_map(
            |(base_velocity, joint_targets, joint_velocities, gripper)| LowLevelCommand {
                base_velocity,
                joint_targets,
                joint_velocities,
                gripper,
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn limits_hold_under_any_commands(commands in proptest::collection::vec((command(), 1usize..40), 1..20)) {
        let limits = RobotLimits::default();
        let dt = 0.005;
        let mut state = RobotState::at_home();
        for (command, repeat) in commands {
            for _ in 0..repeat {
                let before = state;
                state.step(&command, &limits, dt);
                for i in 0..3 {
                    let v = state.base_velocity[i];
                    prop_assert!(v.abs() <= limits.base.velocity[i] + 1e-9, "base axis {i} speed {v}");
                    let a = (v - before.base_velocity[i]) / dt;
                    prop_assert!(a.abs() <= limits.base.acceleration[i] * (1.0 + 1e-9), "base axis {i} accel {a}");
                    prop_assert!(state.base_pose[i].is_finite());
                }
                prop_assert!(limits.joints.contains(&state.joints), "{:?}", state.joints);
                for i in 0..7 {
                    let v = state.joint_velocities[i];
                    prop_assert!(v.abs() <= limits.joints.velocity[i] + 1e-9, "joint {i} speed {v}");
                    let moved = (state.joints[i] - before.joints[i]).abs();
                    prop_assert!(moved <= limits.joints.velocity[i] * dt + 1e-9, "joint {i} moved {moved}");
                    let a = (v - before.joint_velocities[i]) / dt;
                    let at_stop = limits.joints.position[i]
                        .is_some_and(|(lo, hi)| state.joints[i] <= lo || state.joints[i] >= hi);
                    // A servo following a moving target has headroom to close its tracking error.
                    let headroom = if command.joint_velocities[i] != 0.0 && command.is_finite() {
                        sim::robot::STREAM_TRACKING_HEADROOM
                    } else {
                        1.0
                    };
                    let a_max = limits.joints.acceleration[i] * headroom;
                    prop_assert!(at_stop || a.abs() <= a_max * (1.0 + 1e-9), "joint {i} accel {a}");
                }
                prop_assert!((0.0..=1.0).contains(&state.gripper));
                prop_assert!((state.gripper - before.gripper).abs() <= limits.gripper_speed * dt + 1e-12);
            }
        }
    }
}
