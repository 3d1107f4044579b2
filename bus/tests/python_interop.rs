//! Interop: payloads our publishers put on Zenoh are decoded by an independent CDR implementation (PyPI
//! `rosbags`) from our `.msg` files alone, every field compared, and re-serialised to identical bytes.
//! The test command installs rosbags in `.venv` (see `scripts/setup-python.sh`); `TIDYBOT_PYTHON` overrides
//! the interpreter.

mod common;

use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

use bus::msg::geometry_msgs::PoseStamped;
use bus::msg::sensor_msgs::{Image, JointState};
use bus::msg::tidybot_msgs::*;
use bus::msg::Message;
use bus::Qos;
use zenoh::Wait;

fn python() -> PathBuf {
    if let Ok(p) = std::env::var("TIDYBOT_PYTHON") {
        return p.into();
    }
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    assert!(
        venv.exists(),
        "{} not found: run scripts/setup-python.sh (the README's test command does)",
        venv.display()
    );
    venv
}

#[test]
fn rosbags_decodes_what_we_publish_from_the_msg_files_alone() {
    let (a, b) = common::node_pair("interop-pub", "interop-tap");
    // The tap sees raw samples exactly as any Zenoh peer (or a ROS 2 bridge) would.
    let (tx, rx) = mpsc::channel::<(String, String, Vec<u8>)>();
    let _tap = b
        .session()
        .declare_subscriber("tidybot/interop/**")
        .callback(move |s| {
            let _ = tx.send((
                s.key_expr().as_str().to_string(),
                s.encoding().to_string(),
                s.payload().to_bytes().to_vec(),
            ));
        })
        .wait()
        .unwrap();
    let _alive = b.declare_alive().unwrap();
    common::wait_until_alive(&a, "interop-tap");

    let mut expected = Vec::new();
    let mut publishers = Vec::new();
    macro_rules! publish {
        ($ty:ty, $value:expr) => {{
            let value: $ty = $value;
            let key = format!("tidybot/interop/{}", expected.len());
            let p = a.publisher::<$ty>(&key, Qos::STREAM).unwrap();
            p.publish_stamped(&value).unwrap();
            expected.push((key, <$ty>::TYPE_NAME, serde_json::to_value(&value).unwrap()));
            publishers.push(Box::new(p) as Box<dyn std::any::Any>);
        }};
    }
    for_each_example!(publish);

    let dir = std::env::temp_dir().join(format!("bus-interop-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for _ in 0..expected.len() {
        let (key, encoding, payload) = rx.recv_timeout(Duration::from_secs(10)).expect("sample");
        let i = expected.iter().position(|(k, _, _)| *k == key).unwrap();
        let (_, type_name, value) = &expected[i];
        assert_eq!(encoding, format!("application/cdr;{type_name}"));
        std::fs::write(dir.join(format!("{i:02}.cdr")), &payload).unwrap();
        let spec = serde_json::json!({"type": type_name, "expected": value});
        std::fs::write(dir.join(format!("{i:02}.json")), spec.to_string()).unwrap();
    }

    let script =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python/decode_with_rosbags.py");
    let out = std::process::Command::new(python())
        .arg(&script)
        .arg("--msg-dir")
        .arg(bus::msg::msg_dir())
        .arg("--cases")
        .arg(&dir)
        .output()
        .expect("python runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "rosbags check failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(summary["decoded"], expected.len());
    assert_eq!(summary["byte_identical"], expected.len());
    for required in [
        Image::TYPE_NAME,
        JointState::TYPE_NAME,
        ActionChunk::TYPE_NAME,
        PoseStamped::TYPE_NAME,
    ] {
        assert!(summary["types"]
            .as_array()
            .unwrap()
            .iter()
            .any(|t| t == required));
    }
    std::fs::remove_dir_all(dir).ok();
}
