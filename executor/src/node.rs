//! The executor as a bus node: chunks in on `<robot>/policy/chunk`, one action per policy period out as a
//! base pose target on `<robot>/base/cmd` and a tool pose + gripper on `<robot>/arm/cmd` (source `policy`),
//! refusals and counters on `<robot>/status/executor`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Result;
use bus::msg::geometry_msgs::Pose;
use bus::msg::tidybot_msgs::{ActionChunk, ArmCommand, BaseCommand, Status};
use bus::rotation::rotation_6d_to_quaternion;
use bus::time::Time;
use bus::{Delivery, Node, Publisher, Qos, Subscriber};

use crate::schedule::{ChunkSchedule, Counters};

/// Name of the executor's node (`<robot>/alive/executor`, `<robot>/status/executor`).
pub const NODE_NAME: &str = "executor";

#[derive(Debug, Clone)]
pub struct ExecutorConfig {
    /// Rows of a chunk played before the next one is expected.
    pub n_action_steps: usize,
    /// Policy period (s): one action per period.
    pub dt: f64,
    /// The `source` of the commands it sends (the daemons obey only the controller in charge).
    pub source: String,
}

impl Default for ExecutorConfig {
    fn default() -> Self {
        Self {
            n_action_steps: 8,
            dt: 0.1,
            source: "policy".into(),
        }
    }
}

/// The base and arm commands of one 13-D action (layout `bus::layout::ACTION_NAMES`).
pub fn commands(action: &[f32; 13], source: &str) -> (BaseCommand, ArmCommand) {
    let a = action.map(f64::from);
    let r6 = [a[6], a[7], a[8], a[9], a[10], a[11]];
    (
        BaseCommand {
            mode: BaseCommand::MODE_POSE,
            source: source.into(),
            target: [a[0], a[1], a[2]],
            ..Default::default()
        },
        ArmCommand {
            mode: ArmCommand::MODE_TOOL_POSE,
            source: source.into(),
            tool_pose: Pose::new([a[3], a[4], a[5]], rotation_6d_to_quaternion(&r6)),
            gripper: a[12].clamp(0.0, 1.0),
            ..Default::default()
        },
    )
}

pub struct Executor {
    node: Node,
    config: ExecutorConfig,
    schedule: ChunkSchedule,
    chunks: Subscriber<ActionChunk>,
    base: Publisher<BaseCommand>,
    arm: Publisher<ArmCommand>,
    status: Publisher<Status>,
    _alive: bus::liveliness::AliveToken,
}

impl Executor {
    pub fn new(node: Node, config: ExecutorConfig) -> Result<Self> {
        let keys = node.keys().clone();
        Ok(Self {
            chunks: node.subscriber(&keys.policy_chunk(), Delivery::Fifo(8))?,
            base: node.publisher(&keys.base_cmd(), Qos::COMMAND)?,
            arm: node.publisher(&keys.arm_cmd(), Qos::COMMAND)?,
            status: node.publisher(&keys.status(NODE_NAME)?, Qos::STREAM)?,
            _alive: node.declare_alive()?,
            schedule: ChunkSchedule::new(config.n_action_steps),
            config,
            node,
        })
    }

    pub fn counters(&self) -> Counters {
        self.schedule.counters()
    }

    /// One policy period at `now`: take in the chunks that arrived, play the action due.
    pub fn tick(&mut self, now: Time) -> Result<()> {
        for received in self.chunks.drain() {
            if let Err(refusal) = self.schedule.accept(&received.msg, now) {
                self.report(now, Status::WARN, "chunk_refused", &refusal.to_string());
            }
        }
        if let Some(due) = self.schedule.tick(now) {
            let (mut base, mut arm) = commands(&due.action, &self.config.source);
            self.base.publish(&mut base)?;
            self.arm.publish(&mut arm)?;
        }
        Ok(())
    }

    fn report(&self, now: Time, level: u8, code: &str, message: &str) {
        let c = self.schedule.counters();
        let values = [
            ("chunks_accepted", c.chunks_accepted),
            ("chunks_refused", c.chunks_refused),
            ("actions_played", c.actions_played),
            ("actions_skipped", c.actions_skipped),
            ("reserve_ticks", c.reserve_ticks),
            ("underruns", c.underruns),
            ("overlaps", c.overlaps),
        ]
        .map(|(k, v)| bus::msg::diagnostic_msgs::KeyValue {
            key: k.into(),
            value: v.to_string(),
        })
        .to_vec();
        let mut status = Status {
            level,
            node: NODE_NAME.into(),
            code: code.into(),
            message: message.into(),
            values,
            ..Default::default()
        };
        status.header.stamp = now;
        if let Err(e) = self.status.publish(&mut status) {
            tracing::warn!("status not published: {e}");
        }
    }

    /// Ticks once per period of the node's clock (wall time) until `stop`; counters every second.
    pub fn run(&mut self, stop: &AtomicBool) -> Result<()> {
        let period = Duration::from_secs_f64(self.config.dt);
        let mut next = std::time::Instant::now();
        let mut last_report = std::time::Instant::now();
        while !stop.load(Ordering::Relaxed) {
            let now = self.node.clock().now();
            self.tick(now)?;
            if last_report.elapsed() >= Duration::from_secs(1) {
                self.report(now, Status::OK, "counters", "");
                last_report = std::time::Instant::now();
            }
            next += period;
            std::thread::sleep(next.saturating_duration_since(std::time::Instant::now()));
        }
        Ok(())
    }
}
