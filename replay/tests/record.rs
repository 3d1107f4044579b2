//! The recorder node (`replay record`) as a process on a real loopback Zenoh session, fed by this test as the
//! robot and operator: a successful teleoperated episode becomes a dataset episode (read back by our reader
//! and by pyarrow) with its `.rrd` (opened by the rerun CLI), policy and failed episodes become recordings
//! only, SIGTERM finishes the episode in progress as interrupted, and SIGKILL mid-episode leaves every
//! earlier episode and the dataset's totals intact.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use bus::msg::geometry_msgs::Pose;
use bus::msg::sensor_msgs::Image;
use bus::msg::tidybot_msgs::{ArmCommand, ArmState, BaseCommand, BaseState, EpisodeEvent, Status};
use bus::msg::Header;
use bus::scratch_pki::ScratchPki;
use bus::session::{free_loopback_port, loopback_endpoint};
use bus::time::Time;
use bus::{Camera, Delivery, Node, Publisher, Qos, SessionConfig, Subscriber};
use dataset::Dataset;

const REPLAY: &str = env!("CARGO_BIN_EXE_replay");

/// The recorder process; killed if a test fails before it stops it.
struct RecorderProcess(Option<Child>);

impl RecorderProcess {
    fn spawn(pki: &ScratchPki, port: u16, rrd_dir: &Path, dataset: &Path) -> Self {
        let child = Command::new(REPLAY)
            .env("TIDYBOT_PKI", pki.dir())
            .args([
                "record",
                "--mode",
                "client",
                "--connect",
                &loopback_endpoint(port),
            ])
            .arg("--rrd-dir")
            .arg(rrd_dir)
            .arg("--dataset")
            .arg(dataset)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        Self(Some(child))
    }

    fn pid(&self) -> u32 {
        self.0.as_ref().unwrap().id()
    }

    /// Sends SIGTERM and returns the exit status and the last line printed.
    fn terminate(mut self) -> (bool, serde_json::Value) {
        let status = Command::new("kill")
            .args(["-TERM", &self.pid().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let output = self.0.take().unwrap().wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&output.stdout);
        let last = stdout.lines().last().unwrap_or("null");
        (output.status.success(), serde_json::from_str(last).unwrap())
    }

    fn kill(mut self) {
        let mut child = self.0.take().unwrap();
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
    }
}

impl Drop for RecorderProcess {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// This test's side of the bus: what the simulator, daemons and operator would publish.
struct Robot {
    node: Node,
    events: Publisher<EpisodeEvent>,
    cameras: [Publisher<Image>; 2],
    base: Publisher<BaseState>,
    arm: Publisher<ArmState>,
    base_cmd: Publisher<BaseCommand>,
    arm_cmd: Publisher<ArmCommand>,
    recorded: Subscriber<Status>,
    /// The next stamp (simulated seconds, 100 ms apart).
    clock_s: f64,
}

impl Robot {
    fn open(pki: &ScratchPki, port: u16) -> Self {
        let node = Node::open("operator", &pki.session(SessionConfig::router_on(port))).unwrap();
        let keys = node.keys().clone();
        let camera = |c: Camera| {
            node.publisher(&keys.camera_image(c), Qos::SENSOR_RELIABLE)
                .unwrap()
        };
        Self {
            events: node.publisher(&keys.episode_event(), Qos::COMMAND).unwrap(),
            cameras: [camera(Camera::Base), camera(Camera::Wrist)],
            base: node
                .publisher(&keys.base_state(), Qos::SENSOR_RELIABLE)
                .unwrap(),
            arm: node
                .publisher(&keys.arm_state(), Qos::SENSOR_RELIABLE)
                .unwrap(),
            base_cmd: node
                .publisher(&keys.base_cmd_from("teleop").unwrap(), Qos::COMMAND)
                .unwrap(),
            arm_cmd: node
                .publisher(&keys.arm_cmd_from("teleop").unwrap(), Qos::COMMAND)
                .unwrap(),
            recorded: node
                .subscriber(&keys.status("recorder").unwrap(), Delivery::Fifo(16))
                .unwrap(),
            node,
            clock_s: 1.0,
        }
    }

    fn wait_for_recorder(&self) {
        let alive = self.node.watch_alive().unwrap();
        let deadline = Instant::now() + Duration::from_secs(60);
        while !alive.is_alive("recorder") {
            assert!(Instant::now() < deadline, "the recorder did not come up");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn stamp(&self, offset_s: f64) -> Header {
        Header::new(Time::from_secs_f64(self.clock_s + offset_s), "odom")
    }

    fn event(&self, kind: u8, index: u32, seed: u64, controller: &str, success: bool) {
        let event = EpisodeEvent {
            header: self.stamp(0.0),
            kind,
            episode_index: index,
            task: "lift_cube".into(),
            seed,
            controller: controller.into(),
            success,
            detail: String::new(),
        };
        self.events.publish_stamped(&event).unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }

    /// One frame at the next stamp: state `k` (base x = k / 10, gripper k / 100), both images, and 50 ms
    /// later the command that answers it (base x target = k / 10 + 0.05).
    fn frame(&mut self, k: usize) {
        self.clock_s += 0.1;
        let x = k as f64 / 10.0;
        let base = BaseState {
            header: self.stamp(0.0),
            pose: [x, 0.0, 0.0],
            ..Default::default()
        };
        let arm = ArmState {
            header: self.stamp(0.0),
            tool_pose: Pose::new([0.4, 0.0, 0.3], [0.0, 0.0, 0.0, 1.0]),
            gripper: k as f64 / 100.0,
            ..Default::default()
        };
        self.base.publish_stamped(&base).unwrap();
        self.arm.publish_stamped(&arm).unwrap();
        for (c, camera) in self.cameras.iter().enumerate() {
            let image = Image {
                header: self.stamp(0.0),
                width: 4,
                height: 3,
                encoding: "rgb8".into(),
                step: 12,
                data: vec![(10 * k + c) as u8; 36],
                ..Default::default()
            };
            camera.publish_stamped(&image).unwrap();
        }
        let base_cmd = BaseCommand {
            header: self.stamp(0.05),
            mode: BaseCommand::MODE_POSE,
            source: "teleop".into(),
            target: [x + 0.05, 0.0, 0.0],
        };
        let arm_cmd = ArmCommand {
            header: self.stamp(0.05),
            mode: ArmCommand::MODE_TOOL_POSE,
            source: "teleop".into(),
            tool_pose: Pose::new([0.4, 0.0, 0.3], [0.0, 0.0, 0.0, 1.0]),
            gripper: 0.5,
            ..Default::default()
        };
        self.base_cmd.publish_stamped(&base_cmd).unwrap();
        self.arm_cmd.publish_stamped(&arm_cmd).unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }

    /// A whole episode: START, `frames` frames, END; returns the recorder's report of it.
    fn episode(
        &mut self,
        index: u32,
        seed: u64,
        controller: &str,
        frames: usize,
        success: bool,
    ) -> HashMap<String, String> {
        self.event(EpisodeEvent::START, index, seed, controller, false);
        for k in 0..frames {
            self.frame(k);
        }
        self.clock_s += 0.1;
        self.event(EpisodeEvent::END, index, seed, "none", success);
        self.report()
    }

    fn report(&self) -> HashMap<String, String> {
        let status = self
            .recorded
            .recv_timeout(Duration::from_secs(20))
            .expect("the recorder reports every finished episode")
            .msg;
        let mut values: HashMap<String, String> = status
            .values
            .into_iter()
            .map(|kv| (kv.key, kv.value))
            .collect();
        values.insert("verdict".into(), status.message);
        values
    }
}

fn rerun_listing(rrd: &Path) -> String {
    replay::verify::rrd_with_rerun_cli(rrd, &replay::verify::default_rerun())
        .unwrap_or_else(|e| panic!("{}: {e:#}", rrd.display()))
}

fn recordings_named(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .map(|e| e.unwrap().path())
                .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn the_recorder_keeps_demonstrations_records_every_episode_and_survives_sigterm_and_sigkill() {
    let tmp = tempfile::tempdir().unwrap();
    let (rrd_dir, dataset) = (tmp.path().join("rrd"), tmp.path().join("demos"));
    let pki = ScratchPki::new(&[]).unwrap();
    let port = free_loopback_port().unwrap();
    let mut robot = Robot::open(&pki, port);
    let recorder = RecorderProcess::spawn(&pki, port, &rrd_dir, &dataset);
    robot.wait_for_recorder();

    // A successful teleoperated demonstration: into the dataset, its recording beside it.
    let demo = robot.episode(0, 11, "teleop", 5, true);
    assert_eq!(demo["dataset_episode"], "0", "{demo:?}");
    assert_eq!(demo["frames"], "5", "{demo:?}");
    let demo_rrd = dataset.join("rrd/episode_000000.rrd");
    assert_eq!(Path::new(&demo["rrd"]), demo_rrd);
    let listing = rerun_listing(&demo_rrd);
    for entity in [
        "camera/base",
        "camera/wrist",
        "state/base_x",
        "action/base_x",
        "events",
        // The robot, from the daemons' joint reports.
        "world/robot/odom/base_x_link",
        "gripper_base_link/fingers",
        "robot/joints/joint_7",
    ] {
        assert!(listing.contains(entity), "{entity} missing:\n{listing}");
    }
    // Without --sim-scene (a real robot) no seed names the scene, and none is drawn.
    assert!(!listing.contains("world/scene"), "{listing}");

    // The policy's episode and a failed one are recordings only.
    let policy = robot.episode(1, 12, "policy", 3, true);
    assert_eq!(policy["dataset_episode"], "", "{policy:?}");
    assert_eq!(
        Path::new(&policy["rrd"]),
        rrd_dir.join("episode_seed_000012.rrd")
    );
    let failed = robot.episode(2, 13, "teleop", 2, false);
    assert_eq!(failed["dataset_episode"], "", "{failed:?}");
    rerun_listing(&rrd_dir.join("episode_seed_000013.rrd"));

    // Each frame pairs the state at its stamp with the command that answered it.
    let data = Dataset::open(&dataset).unwrap();
    assert_eq!((data.episodes().len(), data.num_frames()), (1, 5));
    for (k, frame) in data.load_episode(0).unwrap().iter().enumerate() {
        let x = k as f32 / 10.0;
        assert!(
            (frame.state[0] - x).abs() < 1e-6,
            "frame {k}: {:?}",
            frame.state
        );
        assert!(
            (frame.action[0] - (x + 0.05)).abs() < 1e-6,
            "frame {k}: {:?}",
            frame.action
        );
        assert_eq!(frame.action[12], 0.5);
    }

    // An END followed at once by the next START (within the END's grace) keeps its verdict.
    robot.event(EpisodeEvent::START, 3, 17, "teleop", false);
    for k in 0..3 {
        robot.frame(k);
    }
    robot.clock_s += 0.1;
    robot.event(EpisodeEvent::END, 3, 17, "none", true);
    // SIGTERM mid-episode: the episode's recording is finished, marked, and kept out of the dataset.
    robot.event(EpisodeEvent::START, 4, 14, "teleop", false);
    let quick = robot.report();
    assert_eq!(
        (quick["verdict"].as_str(), quick["dataset_episode"].as_str()),
        ("success", "1"),
        "{quick:?}"
    );
    robot.frame(0);
    robot.frame(1);
    std::thread::sleep(Duration::from_millis(300));
    let (ok, summary) = recorder.terminate();
    assert!(ok, "{summary}");
    assert_eq!(summary["episodes"], 5, "{summary}");
    assert_eq!(summary["demonstrations"], 2, "{summary}");
    let report = robot.report();
    assert_eq!(report["verdict"], "interrupted: the recorder was stopped");
    assert_eq!(
        (report["seed"].as_str(), report["frames"].as_str()),
        ("14", "2"),
        "{report:?}"
    );
    let interrupted = rerun_listing(&rrd_dir.join("episode_seed_000014.rrd"));
    assert!(interrupted.contains("camera/base"), "{interrupted}");
    assert_eq!(Dataset::open(&dataset).unwrap().episodes().len(), 2);

    // A new recorder appends; SIGKILL in the middle of the next episode loses nothing finished.
    let recorder = RecorderProcess::spawn(&pki, port, &rrd_dir, &dataset);
    robot.wait_for_recorder();
    let second = robot.episode(5, 15, "teleop", 3, true);
    assert_eq!(second["dataset_episode"], "2", "{second:?}");
    robot.event(EpisodeEvent::START, 6, 16, "teleop", false);
    robot.frame(0);
    robot.frame(1);
    recorder.kill();
    let (episodes, frames) = replay::verify::with_our_reader(&dataset).unwrap();
    assert_eq!((episodes, frames), (3, 11));
    let report = replay::verify::with_pyarrow(&dataset, &replay::verify::default_python()).unwrap();
    assert_eq!(
        (report["episodes"].as_u64(), report["frames"].as_u64()),
        (Some(3), Some(11)),
        "{report}"
    );
    assert!(
        recordings_named(&rrd_dir, "episode_seed_000016").is_empty(),
        "a half-written recording under a real name"
    );
}
