//! The episode state machine hands control over the bus: the base daemon obeys only the controller an episode
//! names, stops when the episode ends, and a reset puts the simulated scene back.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use base::controller::BaseConfig;
use base::{BaseDaemon, SimBaseDriver};
use bus::msg::tidybot_msgs::{BaseCommand, BaseState};
use bus::scratch_pki::ScratchPki;
use bus::{Delivery, Node, Qos, SessionConfig};
use sim::server::{BackgroundServer, ServerConfig};
use teleop::{EpisodeOperator, EpisodeState};

#[test]
fn episodes_hand_control_to_one_source_at_a_time() {
    let pki = ScratchPki::new(&[]).unwrap();
    let port = bus::session::free_loopback_port().unwrap();
    let config = ServerConfig {
        task: sim::Task::LiftCube,
        seed: 2,
        ..ServerConfig::default()
    };
    let _sim =
        BackgroundServer::spawn(pki.session(SessionConfig::router_on(port)), config).unwrap();
    let client = pki.session(SessionConfig::client_of(port));
    let daemon_session = client.clone();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let daemon = std::thread::spawn(move || {
        let node = Node::open("base", &daemon_session).unwrap();
        let driver = SimBaseDriver::new(&node).unwrap();
        // Nobody in control until an episode says so.
        BaseDaemon::new(node, driver, BaseConfig::default(), "none")
            .unwrap()
            .run(&flag);
    });
    let teleop = Node::open("teleop", &client).unwrap();
    let _alive = teleop.declare_alive().unwrap();
    let keys = teleop.keys().clone();
    let state = teleop
        .subscriber::<BaseState>(&keys.base_state(), Delivery::Latest(1))
        .unwrap();
    let cmd = teleop
        .publisher::<BaseCommand>(&keys.base_cmd_from("teleop").unwrap(), Qos::COMMAND)
        .unwrap();
    let operator_node = Node::open("operator", &client).unwrap();
    assert!(operator_node
        .watch_alive()
        .unwrap()
        .wait_for("base", true, Duration::from_secs(10)));
    let mut operator = EpisodeOperator::new(operator_node, "lift_cube", 2).unwrap();

    let forward = BaseCommand {
        mode: BaseCommand::MODE_VELOCITY,
        source: "teleop".into(),
        target: [0.2, 0.0, 0.0],
        ..Default::default()
    };
    let drive = |duration: Duration| {
        cmd.repeat(&forward, Duration::from_millis(50), duration)
            .unwrap();
        std::thread::sleep(Duration::from_millis(30));
        state.latest().expect("base state flows").msg
    };

    let before = drive(Duration::from_millis(600));
    assert!(
        before.pose[0].abs() < 1e-9,
        "moved before any episode: {:?}",
        before.pose
    );

    operator.start("teleop").unwrap();
    let moving = drive(Duration::from_millis(1500));
    assert!(
        moving.pose[0] > 0.1,
        "teleop in control but the base stood: {:?}",
        moving.pose
    );

    operator.end(false, "test over").unwrap();
    let ended = drive(Duration::from_millis(1200));
    let later = drive(Duration::from_millis(300));
    assert_eq!(
        ended.pose, later.pose,
        "the base kept moving after the episode ended"
    );
    assert!(later.velocity.iter().all(|v| v.abs() < 1e-9));

    let (event, scene) = operator.reset(7, Duration::from_secs(5)).unwrap();
    assert_eq!(event.seed, 7);
    let scene = scene.expect("the simulator answered the reset");
    assert_eq!((scene.task.as_str(), scene.seed), ("lift_cube", 7));
    assert_eq!(operator.control().state(), &EpisodeState::Idle);
    std::thread::sleep(Duration::from_millis(200));
    let reset = state.latest().unwrap().msg;
    assert!(
        reset.pose[0].abs() < 1e-6,
        "the odometry frame did not reset: {:?}",
        reset.pose
    );

    stop.store(true, Ordering::Relaxed);
    daemon.join().unwrap();
}
