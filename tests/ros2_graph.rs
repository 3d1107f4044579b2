//! The robot side in ROS 2 mode (`--ros2`) against a ROS 2 node written separately from our Rust, from
//! rmw_zenoh's source (`tests/python/ros2_kortex_standin.py`: eclipse-zenoh, rosbags, xxhash): it finds our
//! nodes and publishers through rmw_zenoh's graph tokens, reads the wrist camera and the arm state at the
//! keys those name, and plays ros2_kortex for `arm run --driver ros2`, which drives it in a closed loop while
//! the teleoperator commands the arm.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use bus::msg::tidybot_msgs::{ArmCommand, ArmState, Status};
use bus::msg::Header;
use bus::pki::Role;
use bus::session::loopback_endpoint;
use bus::{Delivery, Qos, Time};
use common::{binary, Proc};

/// The Gen3's home posture, as the stand-in starts.
const HOME: [f64; 7] = arm::joints::HOME;

#[test]
fn a_ros_2_node_finds_reads_and_drives_the_robot_through_rmw_zenoh_s_format() {
    let pki = bus::scratch_pki::ScratchPki::new(&[("kortex", Role::Driver)]).unwrap();
    let dir = pki.dir().display().to_string();
    let port = bus::session::free_loopback_port().unwrap();
    let hub = loopback_endpoint(port);
    let secure = ["--ros2", "--pki", dir.as_str()];
    let _sim = common::sim_router(&hub, &[&["--max-wall-s", "90"][..], &secure].concat());
    let teleop = bus::Node::open_when_up(
        "teleop",
        &pki.session(bus::SessionConfig {
            ros2: true,
            ..bus::SessionConfig::client_of(port)
        }),
        Duration::from_secs(30),
    )
    .unwrap();
    let arm_args = [
        &["run", "--mode", "client", "--connect", &hub][..],
        &secure,
        &["--driver", "ros2", "--controller", "teleop"],
    ]
    .concat();
    let _arm = Proc::spawn(&binary("arm"), &arm_args);
    let file = |p: &str| pki.dir().join(p).display().to_string();
    let standin = std::process::Command::new(replay::verify::default_python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/ros2_kortex_standin.py"))
        .arg("--msg-dir")
        .arg(bus::msg::msg_dir())
        .args(["--endpoint", &hub, "--seconds", "8"])
        .args(["--ca", &file("ca.pem")])
        .args(["--cert", &file("nodes/kortex/cert.pem")])
        .args(["--key", &file("nodes/kortex/key.pem")])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("python runs");
    let mut standin = Proc::from(standin);

    // Through our own ROS 2 mode session: the arm daemon reports the stand-in's joints, then follows a
    // command there and back.
    let _alive = teleop.declare_alive().unwrap();
    let keys = teleop.keys().clone();
    let states = teleop
        .subscriber::<ArmState>(&keys.arm_state(), Delivery::Latest(1))
        .unwrap();
    let status = teleop
        .subscriber::<Status>(&keys.status("arm").unwrap(), Delivery::Fifo(256))
        .unwrap();
    let first = states
        .recv_timeout(Duration::from_secs(30))
        .expect("the arm daemon reports the ROS 2 driver's joints");
    for (q, home) in first.msg.position.iter().zip(HOME) {
        assert!((q - home).abs() < 1e-6, "{:?}", first.msg.position);
    }
    let mut target = HOME;
    target[0] += 0.3;
    let command = ArmCommand {
        header: Header::new(Time::default(), "base_link"),
        mode: ArmCommand::MODE_JOINTS,
        source: "teleop".into(),
        joints: target,
        gripper: 0.5,
        ..Default::default()
    };
    let cmd = teleop
        .publisher::<ArmCommand>(&keys.arm_cmd_from("teleop").unwrap(), Qos::COMMAND)
        .unwrap();
    let start = Instant::now();
    let mut reached = None;
    while start.elapsed() < Duration::from_secs(5) && reached.is_none() {
        cmd.publish(&mut command.clone()).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        reached = states
            .latest()
            .filter(|s| (s.msg.position[0] - target[0]).abs() < 1e-3 && s.msg.gripper > 0.49);
    }
    let reached = reached.unwrap_or_else(|| {
        let said: Vec<String> = status.drain().into_iter().map(|r| r.msg.message).collect();
        panic!(
            "the arm did not reach the commanded joints through the ROS 2 driver; it said {said:?}"
        )
    });
    assert!(
        (reached.msg.gripper - 0.5).abs() < 0.01,
        "{}",
        reached.msg.gripper
    );

    let mut stdout = String::new();
    std::io::Read::read_to_string(&mut standin.child().stdout.take().unwrap(), &mut stdout)
        .unwrap();
    assert!(
        standin.wait(Duration::from_secs(30)).success(),
        "the stand-in failed:\n{stdout}"
    );
    let found: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap_or_default())
        .unwrap_or_else(|e| panic!("{e}: {stdout}"));
    eprintln!("the ROS 2 node found: {found}");
    assert_eq!(found["errors"], serde_json::json!([]), "{found}");
    let nodes = found["nodes"].as_array().unwrap();
    for node in ["/tidybot/sim", "/tidybot/arm", "/tidybot/teleop"] {
        assert!(
            nodes.contains(&node.into()),
            "{node} not in the graph: {found}"
        );
    }
    assert_eq!(
        found["publishers"]["/tidybot/camera/wrist/image"],
        "sensor_msgs::msg::dds_::Image_"
    );
    assert_eq!(
        found["publishers"]["/tidybot/arm/state"],
        "tidybot_msgs::msg::dds_::ArmState_"
    );
    assert!(found["images"].as_u64().unwrap() > 5, "{found}");
    assert_eq!(found["image_encoding"], "rgb8");
    assert!(found["arm_states"].as_u64().unwrap() > 50, "{found}");
    // Every sample's attachment is rmw_zenoh's, its GID the hash of the token of the publisher it came from.
    assert_eq!(found["attachments"]["bad"], 0, "{found}");
    assert!(found["attachments"]["ok"].as_u64().unwrap() > 50);
    // The stand-in played the trajectory points it was sent: the arm ended where it was commanded.
    assert!(found["arm_trajectories"].as_u64().unwrap() > 50, "{found}");
    assert!(
        found["gripper_trajectories"].as_u64().unwrap() >= 1,
        "{found}"
    );
    let joints: Vec<f64> = serde_json::from_value(found["joints"].clone()).unwrap();
    assert!((joints[0] - target[0]).abs() < 1e-3, "{joints:?}");
    let finger = found["finger"].as_f64().unwrap();
    assert!(
        (finger - 0.4).abs() < 1e-3,
        "the finger joint at half of 0.8 rad: {finger}"
    );
}
