//! The base daemon against a real simulator over Zenoh on loopback: targets reached, braking when the
//! controller dies or goes quiet, bad commands refused with reasons, one controller at a time, e-stop latched.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use base::controller::BaseConfig;
use base::{BaseDaemon, SimBaseDriver};
use bus::msg::tidybot_msgs::{BaseCommand, BaseState, EStop, Status};
use bus::pki::Role;
use bus::scratch_pki::ScratchPki;
use bus::{Delivery, Node, Publisher, Qos, SessionConfig, Subscriber};
use sim::server::{BackgroundServer, ServerConfig};

/// Simulator (real time) + base daemon on threads, and an observer node.
struct Rig {
    client: SessionConfig,
    stop: Arc<AtomicBool>,
    daemon: Option<JoinHandle<()>>,
    _sim: BackgroundServer,
    observer: Node,
    state: Subscriber<BaseState>,
    status: Subscriber<Status>,
    /// Last: every session above authenticates with it.
    _pki: ScratchPki,
}

impl Drop for Rig {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.daemon.take() {
            h.join().ok();
        }
    }
}

fn rig(controller: &str) -> Rig {
    rig_at(controller, sim::world::CONTROL_DT)
}

/// The rig with the simulated hardware and the daemon at a control period of `dt`.
fn rig_at(controller: &str, dt: f64) -> Rig {
    let pki = ScratchPki::new(&[("observer", Role::Viewer)]).unwrap();
    let port = bus::session::free_loopback_port().unwrap();
    let sim_config = ServerConfig {
        control_dt: dt,
        ..ServerConfig::default()
    };
    // Everyone is a client of the simulator's session, which routes: the robot's set-up with a router on
    // board (peers behind one hub would not see each other with gossip off).
    let sim =
        BackgroundServer::spawn(pki.session(SessionConfig::router_on(port)), sim_config).unwrap();
    let client = pki.session(SessionConfig::client_of(port));
    let daemon_session = client.clone();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let controller = controller.to_string();
    let daemon = std::thread::spawn(move || {
        let node = Node::open("base", &daemon_session).unwrap();
        let driver = SimBaseDriver::new(&node).unwrap();
        let config = BaseConfig {
            dt,
            ..BaseConfig::default()
        };
        let mut daemon = BaseDaemon::new(node, driver, config, &controller).unwrap();
        daemon.run(&flag);
    });
    let observer = Node::open("observer", &client).unwrap();
    let keys = observer.keys().clone();
    let state = observer
        .subscriber(&keys.base_state(), Delivery::Latest(1))
        .unwrap();
    let status = observer
        .subscriber(&keys.status("base").unwrap(), Delivery::Fifo(64))
        .unwrap();
    assert!(observer
        .watch_alive()
        .unwrap()
        .wait_for("base", true, Duration::from_secs(10)));
    assert!(
        state.recv_timeout(Duration::from_secs(10)).is_some(),
        "no base state"
    );
    Rig {
        client,
        stop,
        daemon: Some(daemon),
        _sim: sim,
        observer,
        state,
        status,
        _pki: pki,
    }
}

impl Rig {
    /// A controlling process: its own session, alive under `name`.
    fn controller(
        &self,
        name: &str,
    ) -> (Node, Publisher<BaseCommand>, bus::liveliness::AliveToken) {
        let node = Node::open(name, &self.client).unwrap();
        let publisher = node
            .publisher(&node.keys().base_cmd_from(name).unwrap(), Qos::COMMAND)
            .unwrap();
        let token = node.declare_alive().unwrap();
        assert!(self
            .observer
            .watch_alive()
            .unwrap()
            .wait_for(name, true, Duration::from_secs(10)));
        (node, publisher, token)
    }

    fn latest(&self) -> BaseState {
        std::thread::sleep(Duration::from_millis(30));
        // A loaded machine (the test command runs tests in parallel) may leave 30 ms without a report.
        self.state
            .latest_within(Duration::from_secs(2))
            .expect("base state flows")
            .msg
    }

    fn codes(&self) -> Vec<String> {
        self.status
            .drain()
            .into_iter()
            .map(|r| r.msg.code)
            .collect()
    }
}

fn command(mode: u8, source: &str, target: [f64; 3]) -> BaseCommand {
    BaseCommand {
        mode,
        source: source.into(),
        target,
        ..Default::default()
    }
}

/// Sends `cmd` at 20 Hz for `duration`.
fn stream(publisher: &Publisher<BaseCommand>, cmd: &BaseCommand, duration: Duration) {
    publisher
        .repeat(cmd, Duration::from_millis(50), duration)
        .unwrap();
}

#[test]
fn a_pose_target_one_metre_away_is_reached_within_a_centimetre() {
    let rig = rig("teleop");
    let (_node, cmd, _alive) = rig.controller("teleop");
    let target = [1.0, 0.0, 0.3];
    stream(
        &cmd,
        &command(BaseCommand::MODE_POSE, "teleop", target),
        Duration::from_millis(4500),
    );
    let state = rig.latest();
    let error = (state.pose[0] - target[0]).hypot(state.pose[1] - target[1]);
    assert!(error < 0.01, "pose {:?}, error {error}", state.pose);
    assert!((state.pose[2] - target[2]).abs() < 0.01);
    assert_eq!(state.mode, BaseState::MODE_POSE);
}

#[test]
fn the_loop_runs_at_250_hz_when_the_driver_does() {
    let rig = rig_at("teleop", 1.0 / 250.0);
    let (_node, cmd, _alive) = rig.controller("teleop");
    let counter = rig
        .observer
        .subscriber::<BaseState>(&rig.observer.keys().base_state(), Delivery::Fifo(1024))
        .unwrap();
    let target = [0.6, -0.4, -0.5];
    stream(
        &cmd,
        &command(BaseCommand::MODE_POSE, "teleop", target),
        Duration::from_millis(3500),
    );
    let states = counter.drain();
    let span = states
        .last()
        .unwrap()
        .msg
        .header
        .stamp
        .seconds_since(states[0].msg.header.stamp);
    let rate = (states.len() - 1) as f64 / span;
    assert!(rate > 200.0, "base state at {rate:.0} Hz");
    let state = rig.latest();
    let error = (state.pose[0] - target[0]).hypot(state.pose[1] - target[1]);
    assert!(error < 0.01, "pose {:?}, error {error}", state.pose);
}

#[test]
fn killing_the_controller_stops_the_base_within_its_braking_distance() {
    let rig = rig("teleop");
    let (node, cmd, alive) = rig.controller("teleop");
    let far = command(BaseCommand::MODE_POSE, "teleop", [2.8, 0.0, 0.0]);
    let start = Instant::now();
    let mut at_speed = None;
    while start.elapsed() < Duration::from_secs(6) {
        cmd.publish(&mut far.clone()).unwrap();
        let s = rig.latest();
        if s.velocity[0] > 0.45 {
            at_speed = Some(s);
            break;
        }
    }
    let before = at_speed.expect("the base reached speed");
    // The process dies: its session and liveliness token go at once, and its commands stop.
    drop((cmd, alive, node));
    std::thread::sleep(Duration::from_secs(2));
    let after = rig.latest();
    let v = before.velocity[0];
    let braking = v * v / (2.0 * 0.5);
    let travelled = after.pose[0] - before.pose[0];
    assert!(
        travelled <= braking + 0.05,
        "travelled {travelled} m after the kill (braking distance {braking} m)"
    );
    assert!(
        after.velocity.iter().all(|v| v.abs() < 1e-6),
        "{:?}",
        after.velocity
    );
    assert!(rig.codes().iter().any(|c| c == "controller_lost"));
}

#[test]
fn bad_commands_leave_the_base_still_with_reasons() {
    let rig = rig("teleop");
    let (_node, cmd, _alive) = rig.controller("teleop");
    let start_pose = rig.latest().pose;
    let bad = [
        command(BaseCommand::MODE_POSE, "teleop", [f64::NAN, 0.0, 0.0]),
        command(BaseCommand::MODE_POSE, "teleop", [1e9, 0.0, 0.0]),
        command(BaseCommand::MODE_POSE, "teleop", [3.5, 0.0, 0.0]),
        command(
            BaseCommand::MODE_VELOCITY,
            "teleop",
            [0.1, f64::INFINITY, 0.0],
        ),
        command(7, "teleop", [0.1, 0.0, 0.0]),
    ];
    for c in &bad {
        stream(&cmd, c, Duration::from_millis(200));
    }
    std::thread::sleep(Duration::from_millis(300));
    let state = rig.latest();
    assert_eq!(state.pose, start_pose, "the base moved");
    let codes = rig.codes();
    for code in [
        "non_finite",
        "outside_workspace",
        "step_too_large",
        "bad_mode",
    ] {
        assert!(codes.iter().any(|c| c == code), "no `{code}` in {codes:?}");
    }
}

#[test]
fn only_the_controller_moves_the_base_and_others_are_counted() {
    let rig = rig("teleop");
    let (_node, cmd, _alive) = rig.controller("policy");
    let start_pose = rig.latest().pose;
    stream(
        &cmd,
        &command(BaseCommand::MODE_VELOCITY, "policy", [0.3, 0.0, 0.0]),
        Duration::from_millis(800),
    );
    assert_eq!(rig.latest().pose, start_pose);
    let statuses: Vec<Status> = rig.status.drain().into_iter().map(|r| r.msg).collect();
    let ignored = statuses
        .iter()
        .find(|s| s.code == "not_controller")
        .expect("a not_controller status");
    assert!(ignored.values.iter().any(|kv| kv.key == "count"));

    // The policy, on its own key, claiming to be the teleoperator: refused by the key it came on.
    stream(
        &cmd,
        &command(BaseCommand::MODE_VELOCITY, "teleop", [0.3, 0.0, 0.0]),
        Duration::from_millis(800),
    );
    assert_eq!(rig.latest().pose, start_pose);
    let codes: Vec<String> = rig.status.drain().into_iter().map(|r| r.msg.code).collect();
    assert!(codes.iter().any(|c| c == "source_mismatch"), "{codes:?}");
    // And on the teleoperator's key, where the router lets only `teleop` publish: nothing arrives.
    let node = Node::open("policy", &rig.client).unwrap();
    let forged = node
        .publisher::<BaseCommand>(&node.keys().base_cmd_from("teleop").unwrap(), Qos::COMMAND)
        .unwrap();
    stream(
        &forged,
        &command(BaseCommand::MODE_VELOCITY, "teleop", [0.3, 0.0, 0.0]),
        Duration::from_millis(800),
    );
    assert_eq!(
        rig.latest().pose,
        start_pose,
        "a forged teleop command moved the base"
    );
}

#[test]
fn watchdog_brakes_when_commands_stop_and_estop_latches() {
    let rig = rig("teleop");
    let (node, cmd, _alive) = rig.controller("teleop");
    let drive = command(BaseCommand::MODE_VELOCITY, "teleop", [0.3, 0.0, 0.0]);
    stream(&cmd, &drive, Duration::from_millis(1200));
    assert!(rig.latest().velocity[0] > 0.25);
    // Silence (the process lives): the watchdog brakes after 250 ms.
    std::thread::sleep(Duration::from_millis(1200));
    let stopped = rig.latest();
    assert!(stopped.velocity[0].abs() < 1e-6, "{:?}", stopped.velocity);
    assert!(rig.codes().iter().any(|c| c == "watchdog"));

    // E-stop: engaged, the base stays still under commands; only an explicit reset frees it.
    let estop: Publisher<EStop> = node.publisher(&node.keys().estop(), Qos::COMMAND).unwrap();
    let mut engage = EStop {
        engaged: true,
        source: "test".into(),
        reason: "button".into(),
        ..Default::default()
    };
    estop.publish(&mut engage).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let held = rig.latest().pose;
    stream(&cmd, &drive, Duration::from_millis(800));
    let state = rig.latest();
    assert_eq!(state.pose, held);
    assert_eq!(state.mode, BaseState::MODE_ESTOP);
    let mut reset = EStop {
        engaged: false,
        source: "test".into(),
        ..Default::default()
    };
    // A reset on the engage key does nothing; on its own key it resets the e-stop, but the base stays
    // still under the same commands until an operator starts an episode again.
    estop.publish(&mut reset).unwrap();
    stream(&cmd, &drive, Duration::from_millis(400));
    assert_eq!(rig.latest().mode, BaseState::MODE_ESTOP);
    let reset_key: Publisher<EStop> = node
        .publisher(&node.keys().estop_reset(), Qos::COMMAND)
        .unwrap();
    reset_key.publish(&mut reset).unwrap();
    rig.codes();
    stream(&cmd, &drive, Duration::from_millis(600));
    let after_reset = rig.latest();
    assert_eq!(after_reset.mode, BaseState::MODE_ESTOP);
    assert_eq!(after_reset.pose, held, "moved after a reset alone");
    assert!(rig
        .codes()
        .iter()
        .any(|c| c == "estop_reset_awaiting_start"));
    let mut start = bus::msg::tidybot_msgs::EpisodeEvent {
        kind: bus::msg::tidybot_msgs::EpisodeEvent::START,
        controller: "teleop".into(),
        ..Default::default()
    };
    node.publisher(&node.keys().episode_event(), Qos::COMMAND)
        .unwrap()
        .publish(&mut start)
        .unwrap();
    stream(&cmd, &drive, Duration::from_millis(800));
    assert!(
        rig.latest().velocity[0] > 0.2,
        "the base did not move after the reset and a START"
    );
}
