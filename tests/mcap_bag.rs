//! `replay bag`, started as the README starts it against a running robot session, writes the robot's topics
//! as a ROS 2 bag in MCAP that Foxglove's `mcap` reader opens and rosbags decodes from our `.msg` files
//! alone, with the values our own decoder reads; `replay export` writes a dataset's episode as such a bag,
//! with the dataset's values.

mod common;

use std::collections::BTreeMap;
use std::time::Duration;

use bus::msg::sensor_msgs::Image;
use bus::msg::tidybot_msgs::{ArmState, BaseCommand, BaseState};
use bus::msg::Message;
use common::{binary, client_when_up, Proc};

/// Our decoder's value of one bagged message, as JSON (None for a type this test does not compare).
fn decoded(type_name: &str, data: &[u8]) -> Option<serde_json::Value> {
    fn value<M: Message>(data: &[u8]) -> serde_json::Value {
        serde_json::to_value(bus::cdr::decode::<M>(data).expect("our decoder reads the bag"))
            .unwrap()
    }
    match type_name {
        ArmState::TYPE_NAME => Some(value::<ArmState>(data)),
        BaseState::TYPE_NAME => Some(value::<BaseState>(data)),
        BaseCommand::TYPE_NAME => Some(value::<BaseCommand>(data)),
        Image::TYPE_NAME => Some(value::<Image>(data)),
        _ => None,
    }
}

/// `tests/python/read_mcap_bag.py`: Foxglove's mcap reader and rosbags (from our .msg files and from the
/// bag's schemas) over the whole bag, `cases` compared; its report.
fn read_back(
    bag: &std::path::Path,
    cases: &[serde_json::Value],
    dir: &std::path::Path,
) -> serde_json::Value {
    let cases_path = dir.join("cases.json");
    std::fs::write(&cases_path, serde_json::to_string(cases).unwrap()).unwrap();
    let script =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/read_mcap_bag.py");
    let out = std::process::Command::new(replay::verify::default_python())
        .arg(&script)
        .arg(bag)
        .arg("--msg-dir")
        .arg(bus::msg::msg_dir())
        .arg("--cases")
        .arg(&cases_path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "the mcap/rosbags reading disagrees:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(stdout.trim()).unwrap()
}

#[test]
fn a_bag_of_the_live_robot_opens_in_mcap_and_decodes_with_rosbags_to_our_values() {
    let port = bus::session::free_loopback_port().unwrap();
    let plan = common::robot_plan(port, &["--controller", "teleop", "--max-wall-s", "60"]);
    let _sim = common::start_node(&plan, "sim");
    let teleop = client_when_up("teleop", port, Duration::from_secs(30));
    let _base = common::start_node(&plan, "base");
    let _arm = common::start_node(&plan, "arm");
    let watch = teleop.watch_alive().unwrap();
    for node in ["sim", "base", "arm"] {
        assert!(
            watch.wait_for(node, true, Duration::from_secs(30)),
            "{node} never came up"
        );
    }
    let tmp = tempfile::tempdir().unwrap();
    let bag_path = tmp.path().join("robot.mcap");
    let connect = format!("tcp/127.0.0.1:{port}");
    let bag = Proc::spawn(
        &binary("replay"),
        &[
            "bag",
            "--mode",
            "client",
            "--connect",
            &connect,
            "--mcap",
            bag_path.to_str().unwrap(),
            "--seconds",
            "3",
        ],
    );
    let base_cmd = common::Teleoperator::on(&teleop, bus::Delivery::Latest(1)).base_cmd;
    for _ in 0..40 {
        base_cmd
            .publish(&mut BaseCommand {
                mode: BaseCommand::MODE_POSE,
                source: "teleop".into(),
                target: [0.2, 0.0, 0.0],
                ..Default::default()
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    let (ok, summary) = bag.finish(Duration::from_secs(30));
    assert!(ok, "replay bag failed: {summary}");
    let topics = summary["topics"].as_object().unwrap();
    for part in [
        "arm/state",
        "base/state",
        "base/cmd/teleop",
        "camera/wrist/image",
    ] {
        assert!(
            topics
                .iter()
                .any(|(t, n)| t.ends_with(part) && n.as_u64() > Some(0)),
            "no {part} in the bag: {summary}"
        );
    }

    // Our own reading of the bag: the first three messages of every topic we compare.
    let bytes = std::fs::read(&bag_path).unwrap();
    let mut cases = Vec::new();
    let mut per_topic: BTreeMap<String, usize> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        let schema = message
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        let seen = per_topic.entry(message.channel.topic.clone()).or_default();
        *seen += 1;
        if *seen > 3 {
            continue;
        }
        if let Some(expected) = decoded(&schema.name, &message.data) {
            cases.push(
                serde_json::json!({"topic": message.channel.topic, "sequence": message.sequence,
                "type": schema.name, "expected": expected}),
            );
        }
    }
    assert_eq!(
        per_topic.values().sum::<usize>() as u64,
        summary["messages"].as_u64().unwrap(),
        "the bag holds every message it counted"
    );
    let report = read_back(&bag_path, &cases, tmp.path());
    assert_eq!(report["profile"], "ros2");
    assert_eq!(report["checked"].as_u64(), Some(cases.len() as u64));
    assert!(
        cases.len() >= 12,
        "four types, three messages each: {}",
        cases.len()
    );
}

#[test]
fn an_exported_dataset_episode_opens_in_mcap_and_decodes_with_rosbags_to_the_datasets_values() {
    use bus::msg::geometry_msgs::{Pose, PoseStamped};
    use bus::msg::sensor_msgs::JointState;
    use bus::msg::Header;
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("demo");
    common::collect_expert("cube_to_bin", 21, 1, &data);
    let bag = tmp.path().join("episode.mcap");
    let (ok, summary) = Proc::spawn(
        &binary("replay"),
        &[
            "export",
            data.to_str().unwrap(),
            "0",
            "--mcap",
            bag.to_str().unwrap(),
        ],
    )
    .finish(Duration::from_secs(60));
    assert!(ok, "{summary}");

    let episode = dataset::Dataset::open(&data)
        .unwrap()
        .load_episode(0)
        .unwrap();
    let n = episode.len();
    assert_eq!(
        summary["topics"]["/tidybot/camera/wrist/image"], n,
        "{summary}"
    );
    let mut cases = Vec::new();
    let mut case = |topic: &str, k: usize, type_name: &str, expected: serde_json::Value| {
        cases.push(serde_json::json!({"topic": topic, "sequence": k, "type": type_name, "expected": expected}));
    };
    for k in [0, n / 2, n - 1] {
        let frame = &episode[k];
        let stamp = bus::Time::from_secs_f64(frame.timestamp as f64);
        let (s, a): (Vec<f64>, Vec<f64>) = (
            frame.state.iter().map(|&v| v as f64).collect(),
            frame.action.iter().map(|&v| v as f64).collect(),
        );
        let tool = PoseStamped {
            header: Header::new(stamp, "base_link"),
            pose: Pose::new([s[3], s[4], s[5]], [s[6], s[7], s[8], s[9]]),
        };
        case(
            "/tidybot/observation/tool_pose",
            k,
            PoseStamped::TYPE_NAME,
            serde_json::to_value(&tool).unwrap(),
        );
        let yaw = a[2] * 0.5;
        let base = PoseStamped {
            header: Header::new(stamp, "odom"),
            pose: Pose::new([a[0], a[1], 0.0], [0.0, 0.0, yaw.sin(), yaw.cos()]),
        };
        case(
            "/tidybot/action/base_pose",
            k,
            PoseStamped::TYPE_NAME,
            serde_json::to_value(&base).unwrap(),
        );
        let gripper = JointState {
            header: Header::new(stamp, ""),
            name: vec!["gripper".into()],
            position: vec![a[12]],
            ..Default::default()
        };
        case(
            "/tidybot/action/gripper",
            k,
            JointState::TYPE_NAME,
            serde_json::to_value(&gripper).unwrap(),
        );
        let wrist = frame.images[1].decode().unwrap();
        let image = Image::rgb8(
            Header::new(stamp, "wrist_camera_link"),
            wrist.width,
            wrist.height,
            wrist.rgb,
        );
        case(
            "/tidybot/camera/wrist/image",
            k,
            Image::TYPE_NAME,
            serde_json::to_value(&image).unwrap(),
        );
    }
    let report = read_back(&bag, &cases, tmp.path());
    assert_eq!(report["profile"], "ros2");
    assert_eq!(
        report["checked"].as_u64(),
        Some(cases.len() as u64),
        "{report}"
    );
    assert_eq!(
        report["topics"]["/tidybot/observation/base_pose"], n,
        "{report}"
    );
}
