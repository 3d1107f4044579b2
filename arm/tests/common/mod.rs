//! What the arm daemon tests share: the simulator as the router, the arm daemon on a thread, a controller.
#![allow(dead_code)]
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use arm::controller::ArmConfig;
use arm::daemon::ArmDaemon;
use arm::driver::{ArmDriver, ArmFeedback, DriverError, SimArmDriver};
use bus::msg::geometry_msgs::Pose as PoseMsg;
use bus::msg::tidybot_msgs::{ArmCommand, ArmState, Status};
use bus::pki::Role;
use bus::scratch_pki::ScratchPki;
use bus::{Delivery, Node, Publisher, Qos, SessionConfig, Subscriber};
use sim::server::{BackgroundServer, ServerConfig};

/// The simulator as the router, the arm daemon on a thread, and a controller `teleop` (all clients).
pub struct Setup {
    pub _sim: BackgroundServer,
    pub stop: Arc<AtomicBool>,
    pub daemon: Option<std::thread::JoinHandle<()>>,
    pub teleop: Option<(Node, bus::liveliness::AliveToken)>,
    pub _observer: Node,
    pub cmd: Publisher<ArmCommand>,
    pub state: Subscriber<ArmState>,
    pub status: Subscriber<Status>,
    /// How another client joins the robot's bus.
    pub client: SessionConfig,
    /// Last: every session above authenticates with it.
    pub _pki: ScratchPki,
    /// This test's turn: shared with the others, or the machine to itself (the flood measures latency).
    pub _turn: Turn,
}

/// The tests of this file run side by side, except the one that measures latency under a flood: the
/// others' simulators and daemons on the same two cores would be measured with it.
static TURNS: std::sync::RwLock<()> = std::sync::RwLock::new(());

pub enum Turn {
    Shared(#[allow(dead_code)] std::sync::RwLockReadGuard<'static, ()>),
    Alone(#[allow(dead_code)] std::sync::RwLockWriteGuard<'static, ()>),
}

impl Turn {
    fn take(alone: bool) -> Self {
        // A test that panicked while holding its turn poisons the lock; the turn is still a turn.
        if alone {
            Turn::Alone(TURNS.write().unwrap_or_else(|e| e.into_inner()))
        } else {
            Turn::Shared(TURNS.read().unwrap_or_else(|e| e.into_inner()))
        }
    }
}

impl Drop for Setup {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.daemon.take() {
            h.join().ok();
        }
    }
}

/// The simulator's driver with its stamps stepped by `step_s` seconds (0: not stepped; a clock fault).
pub struct SteppedClock {
    pub inner: SimArmDriver,
    pub step_s: Arc<AtomicI64>,
}

pub const HOUR_S: i64 = 3600;

impl ArmDriver for SteppedClock {
    fn next_feedback(&mut self, timeout: Duration) -> Result<Option<ArmFeedback>, DriverError> {
        let mut feedback = self.inner.next_feedback(timeout)?;
        let step = self.step_s.load(Ordering::Relaxed);
        if let Some(f) = &mut feedback {
            f.stamp = bus::Time::from_secs_f64(f.stamp.as_secs_f64() + step as f64);
        }
        Ok(feedback)
    }

    fn command(
        &mut self,
        joints: [f64; 7],
        gripper: f64,
        stamp: bus::Time,
    ) -> Result<(), DriverError> {
        self.inner.command(joints, gripper, stamp)
    }
}

pub fn setup() -> Setup {
    setup_with(None, false)
}

/// With `clock_step`: the daemon's driver steps its stamps by that many seconds whenever it is set. `alone`:
/// no other test of this file runs meanwhile.
pub fn setup_with(clock_step: Option<Arc<AtomicI64>>, alone: bool) -> Setup {
    setup_full(clock_step, alone, |port| port)
}

/// As [`setup_with`], the controller `teleop` reaching the router at the port `teleop_port` gives for the
/// router's (a proxy's, to put a faulty link between them).
pub fn setup_full(
    clock_step: Option<Arc<AtomicI64>>,
    alone: bool,
    teleop_port: impl FnOnce(u16) -> u16,
) -> Setup {
    let turn = Turn::take(alone);
    let pki = ScratchPki::new(&[("observer", Role::Viewer)]).unwrap();
    let port = bus::session::free_loopback_port().unwrap();
    let sim = BackgroundServer::spawn(
        pki.session(SessionConfig::router_on(port)),
        ServerConfig::default(),
    )
    .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let client = pki.session(SessionConfig::client_of(port));
    let daemon_session = client.clone();
    let daemon = std::thread::spawn(move || {
        let node = Node::open("arm", &daemon_session).unwrap();
        let driver = SimArmDriver::new(&node).unwrap();
        match clock_step {
            None => ArmDaemon::new(node, driver, ArmConfig::default(), "teleop")
                .unwrap()
                .run(&flag),
            Some(step_s) => {
                let driver = SteppedClock {
                    inner: driver,
                    step_s,
                };
                ArmDaemon::new(node, driver, ArmConfig::default(), "teleop")
                    .unwrap()
                    .run(&flag)
            }
        }
    });
    // The controlling process and a bystander that watches (the test's eyes outlive the controller).
    let teleop = Node::open(
        "teleop",
        &pki.session(SessionConfig::client_of(teleop_port(port))),
    )
    .unwrap();
    let observer = Node::open("observer", &client).unwrap();
    let keys = teleop.keys().clone();
    let state = observer
        .subscriber(&keys.arm_state(), Delivery::Latest(1))
        .unwrap();
    let status = observer
        .subscriber(&keys.status("arm").unwrap(), Delivery::Fifo(64))
        .unwrap();
    let cmd = teleop
        .publisher(&keys.arm_cmd_from("teleop").unwrap(), Qos::COMMAND)
        .unwrap();
    let alive = teleop.declare_alive().unwrap();
    assert!(observer
        .watch_alive()
        .unwrap()
        .wait_for("arm", true, Duration::from_secs(10)));
    assert!(
        state.recv_timeout(Duration::from_secs(10)).is_some(),
        "no arm state"
    );
    Setup {
        _sim: sim,
        stop,
        daemon: Some(daemon),
        teleop: Some((teleop, alive)),
        _observer: observer,
        cmd,
        state,
        status,
        client,
        _pki: pki,
        _turn: turn,
    }
}

impl Setup {
    pub fn latest(&self) -> ArmState {
        std::thread::sleep(Duration::from_millis(30));
        // A loaded machine (the test command runs tests in parallel) may leave 30 ms without a report.
        self.state
            .latest_within(Duration::from_secs(2))
            .expect("arm state flows")
            .msg
    }

    pub fn stream(&self, cmd: &ArmCommand, duration: Duration) {
        self.cmd
            .repeat(cmd, Duration::from_millis(50), duration)
            .unwrap();
    }

    pub fn codes(&self) -> Vec<String> {
        self.statuses().into_iter().map(|s| s.code).collect()
    }

    /// Every status report the daemon made since the last look.
    pub fn statuses(&self) -> Vec<Status> {
        self.status.drain().into_iter().map(|r| r.msg).collect()
    }
}

/// The daemon's per-source counts of superseded commands in the newest `superseded` report of `statuses`.
pub fn superseded_per_source(statuses: &[Status]) -> std::collections::BTreeMap<String, u64> {
    statuses
        .iter()
        .rev()
        .find(|s| s.code == "superseded")
        .map(|s| {
            s.values
                .iter()
                .filter_map(|kv| {
                    Some((
                        kv.key.strip_prefix("from/")?.to_string(),
                        kv.value.parse().ok()?,
                    ))
                })
                .collect()
        })
        .unwrap_or_default()
}

impl Setup {}

/// The arm's state once the watchdog held it short of `target`, asserting it did and said so.
pub fn held_short_of(s: &Setup, target: [f64; 3]) -> ArmState {
    let held = s.latest();
    assert!(
        distance(&held.tool_pose, target) > 0.02,
        "the arm went on to the target"
    );
    assert!(
        held.velocity.iter().all(|v| v.abs() < 1e-6),
        "{:?}",
        held.velocity
    );
    assert!(s.codes().iter().any(|c| c == "watchdog"));
    held
}

pub fn tool_command(position: [f64; 3], quaternion: [f64; 4]) -> ArmCommand {
    ArmCommand {
        mode: ArmCommand::MODE_TOOL_POSE,
        source: "teleop".into(),
        tool_pose: PoseMsg::new(position, quaternion),
        gripper: 0.3,
        ..Default::default()
    }
}

pub fn distance(a: &PoseMsg, b: [f64; 3]) -> f64 {
    let p = &a.position;
    ((p.x - b[0]).powi(2) + (p.y - b[1]).powi(2) + (p.z - b[2]).powi(2)).sqrt()
}

/// A pre-grasp position 25 cm from the tool's `home` (commanded pointing down).
pub fn pre_grasp(home: &PoseMsg) -> [f64; 3] {
    [
        home.position.x - 0.1,
        home.position.y - 0.15,
        home.position.z - 0.15,
    ]
}

/// Floods `key` with `message` from node `policy` as fast as it can until the returned flag is set; the
/// thread returns how many it sent.
pub fn flood<M: bus::Message + Clone>(
    s: &Setup,
    key: &str,
    message: M,
    qos: bus::Qos,
) -> (Arc<AtomicBool>, std::thread::JoinHandle<u64>) {
    let node = bus::Node::open("policy", &s.client).unwrap();
    let publisher = node.publisher::<M>(key, qos).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let thread = std::thread::spawn(move || {
        let _node = node;
        let mut message = message;
        let mut sent = 0u64;
        while !flag.load(Ordering::Relaxed) {
            if publisher.publish(&mut message).is_ok() {
                sent += 1;
            }
        }
        sent
    });
    (stop, thread)
}
