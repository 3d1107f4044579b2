//! The simulated robot the station tests drive: the simulator as the router and both daemons (controller
//! `none` until an episode hands control over), in this process over loopback Zenoh, stopped on drop.

#![allow(dead_code)] // each test file uses its own subset

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use arm::controller::ArmConfig;
use arm::daemon::ArmDaemon;
use arm::driver::SimArmDriver;
use base::controller::BaseConfig;
use base::{BaseDaemon, SimBaseDriver};
use bus::msg::geometry_msgs::Point;
use bus::msg::tidybot_msgs::{ArmState, BaseState};
use bus::pki::Role;
use bus::scratch_pki::ScratchPki;
use bus::{Delivery, Node, SessionConfig, Subscriber};
use sim::server::{BackgroundServer, ServerConfig};

pub struct SimRobot {
    pub port: u16,
    pub stop: Arc<AtomicBool>,
    pub base_state: Subscriber<BaseState>,
    pub arm_state: Subscriber<ArmState>,
    /// The tool position in base_link when the daemons came up.
    pub tool_at_start: Point,
    observer: Node,
    daemons: Vec<JoinHandle<()>>,
    _sim: BackgroundServer,
    /// Every session here authenticates with it (and a test's processes can, through `TIDYBOT_PKI`).
    pub pki: ScratchPki,
}

impl SimRobot {
    /// `lift_cube` on scene `seed`; returns once both daemons are alive and the arm reports.
    pub fn start(seed: u64) -> Self {
        let pki = ScratchPki::new(&[("observer", Role::Viewer)]).unwrap();
        let port = bus::session::free_loopback_port().unwrap();
        let config = ServerConfig {
            task: sim::Task::LiftCube,
            seed,
            ..ServerConfig::default()
        };
        let sim =
            BackgroundServer::spawn(pki.session(SessionConfig::router_on(port)), config).unwrap();
        let client = pki.session(SessionConfig::client_of(port));
        let stop = Arc::new(AtomicBool::new(false));
        let daemons = ["base", "arm"]
            .into_iter()
            .map(|name| {
                let flag = stop.clone();
                let session = client.clone();
                std::thread::spawn(move || {
                    let node = Node::open(name, &session).unwrap();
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
        let observer = Node::open("observer", &client).unwrap();
        let keys = observer.keys().clone();
        let base_state = observer
            .subscriber::<BaseState>(&keys.base_state(), Delivery::Latest(1))
            .unwrap();
        let arm_state = observer
            .subscriber::<ArmState>(&keys.arm_state(), Delivery::Latest(1))
            .unwrap();
        let mut robot = Self {
            port,
            stop,
            base_state,
            arm_state,
            tool_at_start: Point::default(),
            observer,
            daemons,
            _sim: sim,
            pki,
        };
        robot.wait_alive(&["base", "arm"]);
        robot.tool_at_start = robot
            .arm_state
            .recv_timeout(Duration::from_secs(10))
            .expect("arm state")
            .msg
            .tool_pose
            .position;
        robot
    }

    /// Waits until every node in `nodes` is alive.
    pub fn wait_alive(&self, nodes: &[&str]) {
        let watch = self.observer.watch_alive().unwrap();
        for node in nodes {
            assert!(
                watch.wait_for(node, true, Duration::from_secs(20)),
                "{node} never came up"
            );
        }
    }

    /// A client session on the robot's router.
    pub fn client(&self) -> SessionConfig {
        self.pki.session(SessionConfig::client_of(self.port))
    }

    /// The newest base and arm states (after letting the daemons report for `settle`).
    pub fn states(&self, settle: Duration) -> (BaseState, ArmState) {
        std::thread::sleep(settle);
        let base = self.base_state.latest().expect("base state").msg;
        let arm = self.arm_state.latest().expect("arm state").msg;
        (base, arm)
    }
}

impl Drop for SimRobot {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for d in self.daemons.drain(..) {
            let _ = d.join();
        }
    }
}
