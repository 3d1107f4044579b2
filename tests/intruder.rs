//! The intruder of issue 26, written as an outsider would (`tests/python/intruder.py`: eclipse-zenoh, rosbags
//! and our `.msg` files, nothing of ours), against the robot side started as the README starts it (`sim
//! serve`, `base run`, `arm run`). On a plain-TCP bring-up (`--insecure`) it takes the arm, which shows that
//! its messages are ones the daemons act on; on the default bring-up it cannot open a session without a
//! certificate of the robot's CA, and with a viewer's certificate its START, e-stop reset, arm and base
//! commands change nothing.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use bus::msg::tidybot_msgs::{ArmState, BaseState, Status};
use bus::session::loopback_endpoint;
use bus::Delivery;
use common::{binary, Proc};

/// The robot's side on `port`, each process with `extra` flags (`--insecure`, or none: the default): the
/// simulator as the router, then, once `observer` (opened by `open`) reaches it, the daemons as its clients.
fn robot_side(
    port: u16,
    extra: &[&str],
    open: impl FnOnce() -> bus::Node,
) -> (Vec<Proc>, bus::Node) {
    let hub = loopback_endpoint(port);
    let mut sim_args = vec!["serve", "--mode", "router", "--listen", &hub, "--task"];
    sim_args.extend(["lift_cube", "--max-wall-s", "90"]);
    sim_args.extend(extra);
    let mut processes = vec![Proc::spawn(&binary("sim"), &sim_args)];
    let observer = open();
    for daemon in ["base", "arm"] {
        let args = [&["run", "--mode", "client", "--connect", &hub][..], extra].concat();
        processes.push(Proc::spawn(&binary(daemon), &args));
    }
    let watch = observer.watch_alive().unwrap();
    for node in ["sim", "base", "arm"] {
        assert!(
            watch.wait_for(node, true, Duration::from_secs(60)),
            "{node} never came up"
        );
    }
    (processes, observer)
}

/// Runs the intruder with `args`; returns its JSON summary.
fn intrude(port: u16, args: &[&str]) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/intruder.py");
    let out = std::process::Command::new(replay::verify::default_python())
        .arg(script)
        .arg("--msg-dir")
        .arg(bus::msg::msg_dir())
        .args(["--endpoint", &loopback_endpoint(port)])
        .args(args)
        .output()
        .expect("python runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "intruder.py failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(stdout.lines().last().unwrap_or_default())
        .unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

/// How much the robot moved while `during` ran: the largest change of any arm joint (rad), and the base's
/// largest speed (m/s) and change of pose (m or rad; its odometry restarts at each START).
struct Motion {
    joints: f64,
    base_speed: f64,
    base_pose: f64,
}

fn motion(observer: &bus::Node, during: impl FnOnce()) -> Motion {
    let keys = observer.keys();
    let arm = observer
        .subscriber::<ArmState>(&keys.arm_state(), Delivery::Fifo(4096))
        .unwrap();
    let base = observer
        .subscriber::<BaseState>(&keys.base_state(), Delivery::Fifo(4096))
        .unwrap();
    let first = |what| -> bus::Received<ArmState> {
        arm.recv_timeout(Duration::from_secs(10))
            .unwrap_or_else(|| panic!("no arm state {what}"))
    };
    let before = first("before").msg.position;
    let base_before = base
        .recv_timeout(Duration::from_secs(10))
        .expect("base state flows")
        .msg
        .pose;
    during();
    // What was commanded last has had half a second to act.
    std::thread::sleep(Duration::from_millis(500));
    let arms = arm.drain();
    let bases = base.drain();
    let after = arms.last().map(|r| r.msg.position).unwrap_or(before);
    let largest = |pairs: &mut dyn Iterator<Item = f64>| pairs.fold(0.0, f64::max);
    Motion {
        joints: largest(&mut before.iter().zip(after).map(|(a, b)| (a - b).abs())),
        base_speed: largest(
            &mut bases
                .iter()
                .map(|r| r.msg.velocity[0].hypot(r.msg.velocity[1])),
        ),
        base_pose: largest(
            &mut bases
                .iter()
                .flat_map(|r| (0..3).map(move |i| (r.msg.pose[i] - base_before[i]).abs())),
        ),
    }
}

#[test]
fn on_plain_tcp_the_intruder_takes_the_arm() {
    let port = bus::session::free_loopback_port().unwrap();
    let (_robot, observer) = robot_side(port, &["--insecure"], || {
        let plain = bus::SessionConfig::client_of(port).insecure();
        bus::Node::open_when_up("observer", &plain, Duration::from_secs(60)).unwrap()
    });
    let status = observer
        .subscriber::<Status>(&observer.keys().status("arm").unwrap(), Delivery::Fifo(256))
        .unwrap();
    let mut summary = serde_json::Value::Null;
    let moved = motion(&observer, || summary = intrude(port, &["--seconds", "2"]));
    assert_eq!(summary["opened"], true, "{summary}");
    let said: Vec<String> = status
        .drain()
        .into_iter()
        .map(|r| format!("{}: {}", r.msg.code, r.msg.message))
        .collect();
    assert!(
        moved.joints > 0.05 && moved.base_speed > 0.05,
        "the daemons act on the intruder's messages over plain TCP (arm moved {} rad, base up to {} m/s; \
         the arm said {said:?})",
        moved.joints,
        moved.base_speed
    );
}

#[test]
fn on_the_default_bring_up_the_intruder_cannot_move_the_robot() {
    let port = bus::session::free_loopback_port().unwrap();
    // The observer: a viewer of the robot's own, watching the arm.
    let (_robot, observer) = robot_side(port, &[], || {
        common::client_when_up("recorder", port, Duration::from_secs(60))
    });
    let pki = common::test_pki();
    let file = |p: &str| pki.join(p).display().to_string();
    let robot_ca = file("ca.pem");
    let another = tempfile::tempdir().unwrap();
    let other_ca = bus::pki::Pki::init(another.path(), "tidybot").unwrap();
    let forged = other_ca.issue("viewer", bus::pki::Role::Viewer).unwrap();
    let (forged_cert, forged_key) = (
        forged.certificate.display().to_string(),
        forged.private_key.display().to_string(),
    );
    let other_ca_pem = forged.ca_certificate.display().to_string();

    let refused: [(&str, Vec<&str>); 4] = [
        ("plain TCP", vec![]),
        ("TLS without a certificate", vec!["--ca", &robot_ca]),
        (
            "a certificate of another CA",
            vec![
                "--ca",
                &other_ca_pem,
                "--cert",
                &forged_cert,
                "--key",
                &forged_key,
            ],
        ),
        (
            "another CA's certificate, trusting the robot's",
            vec![
                "--ca",
                &robot_ca,
                "--cert",
                &forged_cert,
                "--key",
                &forged_key,
            ],
        ),
    ];
    for (what, args) in refused {
        let summary = intrude(port, &[&args[..], &["--try-open-only"]].concat());
        assert_eq!(summary["opened"], false, "{what}: {summary}");
    }

    // A viewer's own certificate: a session, but nothing it sends that moves the robot gets through,
    // and the router (the simulator) says what it refused on its status.
    let router_status = observer
        .subscriber::<Status>(&observer.keys().status("sim").unwrap(), Delivery::Fifo(256))
        .unwrap();
    let (cert, key) = (file("nodes/viewer/cert.pem"), file("nodes/viewer/key.pem"));
    let started = Instant::now();
    let mut summary = serde_json::Value::Null;
    let moved = motion(&observer, || {
        summary = intrude(
            port,
            &[
                "--name",
                "viewer",
                "--ca",
                &robot_ca,
                "--cert",
                &cert,
                "--key",
                &key,
                "--seconds",
                "2",
            ],
        )
    });
    assert_eq!(summary["opened"], true, "{summary}");
    assert!(summary["published"].as_u64().unwrap() > 50, "{summary}");
    assert!(started.elapsed() >= Duration::from_secs(2));
    assert!(
        moved.joints < 1e-6 && moved.base_pose < 1e-6,
        "a viewer's commands never reach the daemons (arm moved {} rad, base {})",
        moved.joints,
        moved.base_pose
    );
    let deadline = Instant::now() + Duration::from_secs(10);
    let refused = loop {
        let newest = router_status
            .drain()
            .into_iter()
            .rfind(|r| r.msg.code == bus::refusals::CODE);
        let viewer_puts = |s: &Status| {
            s.values
                .iter()
                .find(|v| v.key == "viewer/put")
                .and_then(|v| v.value.parse::<u64>().ok())
                .unwrap_or(0)
        };
        // Its START, e-stop reset, arm and base commands: each refused, each counted.
        if let Some(r) = newest.filter(|r| viewer_puts(&r.msg) >= 4) {
            break r.msg;
        }
        assert!(
            Instant::now() < deadline,
            "the router never reported the viewer's refused commands"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(refused.message.contains("viewer"), "{}", refused.message);
}
