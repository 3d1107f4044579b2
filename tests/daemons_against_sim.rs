//! The onboard processes as separate OS processes: `sim serve` (the robot's hub, in router mode), `base run`
//! and `arm run` as its clients, and this test as the teleoperator. A base target 1 m away and a pre-grasp tool
//! pose 20 cm away are reached.

mod common;

use std::time::{Duration, Instant};

use bus::msg::geometry_msgs::Pose;
use bus::msg::tidybot_msgs::{ArmCommand, BaseCommand};
use bus::Delivery;

/// The 2F-85 pointing at the floor (a pre-grasp orientation).
const POINTING_DOWN: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

#[test]
fn base_and_arm_daemons_drive_the_simulated_robot_across_processes() {
    let robot = common::robot_side(&["base", "arm"]);
    let teleop = &robot.teleop;
    let common::Teleoperator {
        base_state,
        arm_state,
        base_cmd,
        arm_cmd,
    } = common::Teleoperator::on(teleop, Delivery::Latest(1));
    let home = arm_state
        .recv_timeout(Duration::from_secs(10))
        .expect("arm state")
        .msg
        .tool_pose;
    let base_target = [1.0, 0.0, 0.0];
    let tool_target = [
        home.position.x - 0.1,
        home.position.y + 0.1,
        home.position.z - 0.14,
    ];
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(4500) {
        base_cmd
            .publish(&mut BaseCommand {
                mode: BaseCommand::MODE_POSE,
                source: "teleop".into(),
                target: base_target,
                ..Default::default()
            })
            .unwrap();
        arm_cmd
            .publish(&mut ArmCommand {
                mode: ArmCommand::MODE_TOOL_POSE,
                source: "teleop".into(),
                tool_pose: Pose::new(tool_target, POINTING_DOWN),
                gripper: 0.0,
                ..Default::default()
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(50));
    let base = base_state.latest().expect("base state").msg;
    let arm = arm_state.latest().expect("arm state").msg;
    let base_error = (base.pose[0] - base_target[0]).hypot(base.pose[1] - base_target[1]);
    assert!(base_error < 0.01, "base at {:?}", base.pose);
    let p = arm.tool_pose.position;
    let arm_error = ((p.x - tool_target[0]).powi(2)
        + (p.y - tool_target[1]).powi(2)
        + (p.z - tool_target[2]).powi(2))
    .sqrt();
    assert!(
        arm_error < 0.005,
        "tool at {p:?}, {arm_error} m from {tool_target:?}"
    );
}
