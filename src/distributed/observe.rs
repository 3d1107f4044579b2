//! What the operator reads off the bus about a session, shared by the lock-stepped and the wall-clock
//! sessions: the verdict of an episode, which lost process fails it, the executor's counters, whether the robot holds still, the recorder's
//! recording of an episode.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Result};
use bus::liveliness::AliveWatch;
use bus::lockstep::Newest;
use bus::msg::tidybot_msgs::{ArmState, BaseState, Status};
use bus::{Delivery, Node, Subscriber};
use executor::Counters;

/// How long the recorder may take to write an episode's recording after its END.
const RECORDING_LIMIT: Duration = Duration::from_secs(60);

/// A process whose loss stops the robot mid-episode (the daemons hold it within their watchdog) and fails
/// that episode only; it is started again for the next one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct MotionNode {
    pub name: &'static str,
    /// As a failure names it.
    pub what: &'static str,
}

/// The processes that compute the robot's actions and play them.
const MOTION_NODES: [MotionNode; 2] = [
    MotionNode {
        name: policy::serve::NODE_NAME,
        what: "the policy server",
    },
    MotionNode {
        name: executor::node::NODE_NAME,
        what: "the executor",
    },
];

/// The names of the motion processes: the session goes on without them (see [`lost_motion_node`]).
pub(crate) fn motion_node_names() -> [&'static str; 2] {
    MOTION_NODES.map(|n| n.name)
}

/// The first of the motion processes that is no longer alive.
pub(crate) fn lost_motion_node(alive: &AliveWatch) -> Option<MotionNode> {
    MOTION_NODES.into_iter().find(|n| !alive.is_alive(n.name))
}

impl MotionNode {
    /// The episode's failure.
    pub fn failure(self) -> String {
        format!("{} died mid-rollout", self.what)
    }
}

/// The END's detail: `success`, `failure`, or `failure: <why the episode could not run to its end>`.
pub(crate) fn verdict(failure: Option<&str>, success: bool) -> String {
    match (failure, success) {
        (Some(reason), _) => format!("failure: {reason}"),
        (None, true) => "success".into(),
        (None, false) => "failure".into(),
    }
}

/// The executor's counters as its newest status reports them (zero before it reported).
pub(crate) fn executor_counters(status: &mut Newest<Status>) -> Counters {
    status
        .get()
        .map_or_else(Counters::default, |s| Counters::from_status(&s.values))
}

/// Whether the daemons are stopping or stopped (after their controller went away).
pub(crate) fn robot_holding(base: &mut Newest<BaseState>, arm: &mut Newest<ArmState>) -> bool {
    let base = base.get().map(|b| b.mode);
    let arm = arm.get().map(|a| a.mode);
    matches!(
        base,
        Some(BaseState::MODE_BRAKING | BaseState::MODE_IDLE | BaseState::MODE_ESTOP)
    ) && matches!(arm, Some(ArmState::MODE_HOLDING | ArmState::MODE_ESTOP))
}

/// The recorder's `.rrd` of episode `index`, once it reports it on `recorded` (lock-stepped, the recorder
/// finishes an episode at the tick its END was stamped on, which the operator holds meanwhile).
pub(crate) fn recording_of(recorded: &Subscriber<Status>, index: u32) -> Result<PathBuf> {
    let deadline = std::time::Instant::now() + RECORDING_LIMIT;
    loop {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        let Some(report) = recorded.recv_timeout(left) else {
            bail!("the recorder did not report episode {index} within {RECORDING_LIMIT:?} (logs/recorder.log)");
        };
        let value = |key: &str| {
            let kv = report.msg.values.iter().find(|kv| kv.key == key);
            kv.map(|kv| kv.value.clone()).unwrap_or_default()
        };
        if value("episode_index") == index.to_string() {
            return Ok(PathBuf::from(value("rrd")));
        }
    }
}

pub(crate) fn newest<M: bus::Message>(node: &Node, key: &str) -> Result<Newest<M>> {
    Ok(Newest::new(node.subscriber(key, Delivery::Latest(1))?))
}
