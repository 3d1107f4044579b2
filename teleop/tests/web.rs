//! The phone page in a real headless Chromium (Debian's `chromium`, installed by the test command) against
//! the simulator and both daemons over loopback: the page's own scripted session (`?selftest=1`) presses
//! Start, holds the on-screen arm and base controls (the clutch held while a button is down), sets the
//! gripper slider, sends one sample a second old, presses End and then Reset. The arm and base move as
//! commanded, the hand stays put in the world while the base drives, the stale sample is dropped and
//! counted, the buttons walk the episode state machine, and the recorder node writes the episode.

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use bus::Node;
use common::SimRobot;
use replay::recorder::{Recorder, RecorderConfig};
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
    let robot = SimRobot::start(4);
    let tool_at_start = robot.tool_at_start;
    // The recorder node beside them, as an operator runs it (`replay record --dataset ...`).
    let recordings = tempfile::tempdir().unwrap();
    let recorder_config = RecorderConfig {
        rrd_dir: recordings.path().join("rrd"),
        dataset: Some(recordings.path().join("demos")),
        lockstep: false,
        sim_scene: true,
    };
    let recorder = {
        let flag = robot.stop.clone();
        let node = Node::open(replay::recorder::NODE_NAME, &robot.client()).unwrap();
        let mut recorder = Recorder::new(node, recorder_config).unwrap();
        std::thread::spawn(move || recorder.run(&flag).unwrap())
    };
    robot.wait_alive(&[replay::recorder::NODE_NAME]);

    let node = Node::open("teleop", &robot.client()).unwrap();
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
    let (base, arm) = robot.states(Duration::from_millis(300));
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

    drop(robot); // stops the daemons and the recorder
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

/// `teleop web` as the README starts it (the binary, not the library): it comes up, serves the page over
/// HTTP, and stops when killed. It once panicked at start-up on a flag declared twice.
#[test]
fn teleop_web_starts_as_the_readme_says_and_serves_the_page() {
    use std::io::{BufRead, Read, Write};
    let robot = SimRobot::start(5);
    let http = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let address = http.local_addr().unwrap();
    drop(http);
    let hub = bus::session::loopback_endpoint(robot.port);
    let mut child = Command::new(env!("CARGO_BIN_EXE_teleop"))
        .env("TIDYBOT_PKI", robot.pki.dir())
        .args([
            "web",
            "--mode",
            "client",
            "--connect",
            &hub,
            "--task",
            "lift_cube",
        ])
        .args(["--http", &address.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("teleop web starts");
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut said = Vec::new();
    while !said
        .iter()
        .any(|l: &String| l.contains("teleop page on http://"))
    {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) => said.push(line),
            Err(_) => {
                let _ = child.kill();
                panic!(
                    "teleop web did not come up: {said:#?} (exit: {:?})",
                    child.try_wait()
                );
            }
        }
    }
    let mut stream = std::net::TcpStream::connect(address).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    write!(
        stream,
        "GET / HTTP/1.1\r\nHost: {address}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut page = String::new();
    stream.read_to_string(&mut page).unwrap();
    let _ = child.kill();
    let _ = child.wait();
    assert!(page.starts_with("HTTP/1.1 200"), "{page}");
    assert!(
        page.contains("<html") && page.contains("/ws"),
        "not the teleop page: {page}"
    );
}
