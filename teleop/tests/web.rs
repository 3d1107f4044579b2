//! The phone page in a real headless Chromium (Debian's `chromium`, installed by the test command) against
//! the simulator and both daemons over loopback: the page's own scripted session (`?selftest=1`) presses
//! Start, holds the on-screen arm and base controls (the clutch held while a button is down), sets the
//! gripper slider, sends one sample a second old, presses End and then Reset. The arm and base move as
//! commanded, the hand stays put in the world while the base drives, the stale sample is dropped and
//! counted, the buttons walk the episode state machine, and the recorder node writes the episode.

use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use arm::controller::ArmConfig;
use arm::daemon::ArmDaemon;
use arm::driver::SimArmDriver;
use base::controller::BaseConfig;
use base::{BaseDaemon, SimBaseDriver};
use bus::msg::tidybot_msgs::{ArmState, BaseState};
use bus::{Delivery, Node, SessionConfig};
use replay::recorder::{Recorder, RecorderConfig};
use sim::server::{BackgroundServer, ServerConfig};
use teleop::web::{StationStatus, WebTeleop};

fn chromium() -> std::path::PathBuf {
    for name in ["chromium", "chromium-browser"] {
        if let Ok(out) = Command::new("sh")
            .args(["-c", &format!("command -v {name}")])
            .output()
        {
            let path = String::from_utf8_lossy(&out.stdout).trim().to_string();
            if out.status.success() && !path.is_empty() {
                return path.into();
            }
        }
    }
    panic!(
        "chromium is not installed: the test command (scripts/test.sh) installs Debian's chromium"
    );
}

/// Kills the browser when the test ends, however it ends.
struct Browser(std::process::Child);

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn wait_for(server: &WebTeleop, what: &str, ok: impl Fn(&StationStatus) -> bool) -> StationStatus {
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        let status = server.status();
        if ok(&status) {
            return status;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}: {status:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn the_phone_page_drives_the_simulated_robot_in_a_real_browser() {
    let port = bus::session::free_loopback_port().unwrap();
    let config = ServerConfig {
        task: sim::Task::LiftCube,
        seed: 4,
        ..ServerConfig::default()
    };
    let _sim = BackgroundServer::spawn(SessionConfig::router_on(port), config).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let daemons: Vec<_> = ["base", "arm"]
        .into_iter()
        .map(|name| {
            let flag = stop.clone();
            std::thread::spawn(move || {
                let node = Node::open(name, &SessionConfig::client_of(port)).unwrap();
                if name == "base" {
                    let driver = SimBaseDriver::new(&node).unwrap();
                    BaseDaemon::new(node, driver, BaseConfig::default(), "none")
                        .unwrap()
                        .run(&flag);
                } else {
                    let driver = SimArmDriver::new(&node).unwrap();
                    ArmDaemon::new(node, driver, ArmConfig::default(), "none")
                        .unwrap()
                        .run(&flag);
                }
            })
        })
        .collect();
    // The recorder node beside them, as an operator runs it (`replay record --dataset ...`).
    let recordings = tempfile::tempdir().unwrap();
    let recorder_config = RecorderConfig {
        rrd_dir: recordings.path().join("rrd"),
        dataset: Some(recordings.path().join("demos")),
        lockstep: false,
    };
    let recorder = {
        let flag = stop.clone();
        let node =
            Node::open(replay::recorder::NODE_NAME, &SessionConfig::client_of(port)).unwrap();
        let mut recorder = Recorder::new(node, recorder_config).unwrap();
        std::thread::spawn(move || recorder.run(&flag).unwrap())
    };
    let observer = Node::open("observer", &SessionConfig::client_of(port)).unwrap();
    let keys = observer.keys().clone();
    let base_state = observer
        .subscriber::<BaseState>(&keys.base_state(), Delivery::Latest(1))
        .unwrap();
    let arm_state = observer
        .subscriber::<ArmState>(&keys.arm_state(), Delivery::Latest(1))
        .unwrap();
    let watch = observer.watch_alive().unwrap();
    for node in ["base", "arm", replay::recorder::NODE_NAME] {
        assert!(
            watch.wait_for(node, true, Duration::from_secs(20)),
            "{node} never came up"
        );
    }
    let tool_at_start = arm_state
        .recv_timeout(Duration::from_secs(10))
        .expect("arm state")
        .msg
        .tool_pose
        .position;

    let node = Node::open("teleop", &SessionConfig::client_of(port)).unwrap();
    let server = WebTeleop::spawn("127.0.0.1:0".parse().unwrap(), node, "lift_cube", 4).unwrap();
    let profile = tempfile::tempdir().unwrap();
    let url = format!("http://{}/?selftest=1", server.address());
    let _browser = Browser(
        Command::new(chromium())
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--disable-background-timer-throttling",
                &format!("--user-data-dir={}", profile.path().display()),
                &url,
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromium starts"),
    );

    let ended = wait_for(&server, "the page to end its episode", |s| {
        s.episode.starts_with("ended")
    });
    std::thread::sleep(Duration::from_millis(300));
    let base = base_state.latest().expect("base state").msg;
    let arm = arm_state.latest().expect("arm state").msg;
    assert_eq!(ended.malformed, 0, "{ended:?}");
    assert!(
        ended.stale >= 1,
        "the second-old sample was not dropped: {ended:?}"
    );
    assert!(ended.received >= 60, "{ended:?}");
    assert!(ended.commands_sent >= 60, "{ended:?}");
    // The base button drove the base forward ~0.15 m (1.5 s at 0.1 m/s).
    assert!(
        base.pose[0] > 0.08 && base.pose[1].abs() < 0.03,
        "base at {:?}",
        base.pose
    );
    // The arm button moved the tool ~0.15 m forward; then, while the base drove, the hand stayed where it
    // was in the world (the arm is on the base's centre axis and the base did not turn).
    let p = arm.tool_pose.position;
    let world_x = base.pose[0] + p.x;
    assert!(
        (world_x - (tool_at_start.x + 0.15)).abs() < 0.05,
        "tool at x {world_x:.3} in the world, started at {:.3}",
        tool_at_start.x
    );
    assert!(
        (p.z - tool_at_start.z).abs() < 0.03,
        "the tool moved in z: {p:?}"
    );
    assert!(arm.gripper > 0.5, "gripper at {}", arm.gripper);

    let reset = wait_for(&server, "the reset", |s| {
        s.episode == "idle" && s.episode_index == 1
    });
    assert!(reset.last_error.is_none(), "{reset:?}");

    stop.store(true, Ordering::Relaxed);
    for d in daemons {
        d.join().unwrap();
    }
    // The recorder wrote the teleoperated episode: the simulator judged it a failure (the self-test does
    // not lift the cube), so it is a recording, not a demonstration.
    let recorded = recorder.join().unwrap();
    let episode = recorded.first().expect("the episode was recorded");
    assert!(
        episode.verdict.contains("judged it a failure"),
        "{episode:?}"
    );
    assert_eq!(episode.dataset_episode, None);
    assert!(episode.frames >= 20, "{episode:?}");
    let listing =
        replay::verify::rrd_with_rerun_cli(&episode.rrd, &replay::verify::default_rerun()).unwrap();
    for entity in ["camera/wrist", "state/base_x", "action/arm_pos_x", "events"] {
        assert!(listing.contains(entity), "{entity} missing:\n{listing}");
    }
}
