//! The executor as a bus node: chunks in on `<robot>/policy/chunk`, one action per policy period out as a
//! base pose target on `<robot>/base/cmd/policy` and a tool pose + gripper on `<robot>/arm/cmd/policy` (source
//! `policy`),
//! refusals and counters on `<robot>/status/executor`.
//!
//! On the wall clock (`run`) it wakes on the period grid of the chunk in charge, so each row goes out at its
//! due time, and a chunk that arrives takes over at the first row whose due time has not passed (the rows
//! it computed for instants already gone are skipped as stale). It follows the episode events: a START or
//! RESET clears the chunk in charge, and a chunk computed from an observation before the START is refused.
//! Every played row's lateness and every chunk's observation-to-action latency are reported. Lock-stepped with the simulator (`run_lockstep`) it follows
//! `<robot>/sim/clock`: a period starts on the tick after the camera frame that opens it, so a chunk computed
//! from that frame is in, and the action due at the frame's time goes out stamped with the tick's time. The
//! daemons (also lock-stepped) apply it at their next report; a new scene (the tick's episode counter) clears
//! the chunk in charge.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result};
use bus::layout::ActionTargets;
use bus::lockstep::{ticks_per_period, Lockstep};
use bus::msg::tidybot_msgs::{ActionChunk, ArmCommand, BaseCommand, EpisodeEvent, Status};
use bus::time::Time;
use bus::{Delivery, Node, Publisher, Qos, Subscriber};

use crate::schedule::{ChunkSchedule, Counters};
use crate::timing::PlayTiming;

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
    /// Follow the simulator's ticks (`run_lockstep`) rather than the wall clock.
    pub lockstep: bool,
    /// Rows of each new chunk blended with the one it replaces (`ChunkSchedule::with_blending`; 0: off).
    pub blend_rows: usize,
}

impl Default for ExecutorConfig {
    fn default() -> Self {
        Self {
            n_action_steps: 8,
            dt: bus::layout::POLICY_DT,
            source: "policy".into(),
            lockstep: false,
            blend_rows: 0,
        }
    }
}

/// The base and arm commands of one 13-D action (layout `bus::layout::ACTION_NAMES`).
pub fn commands(action: &[f32; 13], source: &str) -> (BaseCommand, ArmCommand) {
    ActionTargets::from_action(action).commands(source)
}

/// The 13-D action a pair of executor commands stands for: the inverse of [`commands`].
pub fn action(base: &BaseCommand, arm: &ArmCommand) -> [f32; 13] {
    let p = &arm.tool_pose.position;
    let q = &arm.tool_pose.orientation;
    ActionTargets {
        base: base.target,
        tool_position: [p.x, p.y, p.z],
        tool_quaternion: [q.x, q.y, q.z, q.w],
        gripper: arm.gripper,
    }
    .to_action()
}

pub struct Executor {
    node: Node,
    config: ExecutorConfig,
    schedule: ChunkSchedule,
    chunks: Subscriber<ActionChunk>,
    events: Subscriber<EpisodeEvent>,
    /// Chunks stamped before this were computed for an earlier scene (wall clock: the last START or RESET).
    episode_start: Time,
    timing: PlayTiming,
    base: Publisher<BaseCommand>,
    arm: Publisher<ArmCommand>,
    status: Publisher<Status>,
    lockstep: Option<Lockstep>,
    _alive: bus::liveliness::AliveToken,
}

impl Executor {
    pub fn new(node: Node, config: ExecutorConfig) -> Result<Self> {
        let keys = node.keys().clone();
        Ok(Self {
            chunks: node.subscriber(&keys.policy_chunk(), Delivery::Fifo(8))?,
            events: node.subscriber(&keys.episode_event(), Delivery::Fifo(64))?,
            episode_start: Time::ZERO,
            timing: PlayTiming::default(),
            // On the source's own keys, which the router lets this identity use for it (bus::acl::SPEAKS_FOR).
            base: node.publisher(&keys.base_cmd_from(&config.source)?, Qos::COMMAND)?,
            arm: node.publisher(&keys.arm_cmd_from(&config.source)?, Qos::COMMAND)?,
            status: node.publisher(&keys.status(NODE_NAME)?, Qos::STREAM)?,
            // Subscribed to the ticks before going alive: the simulator waits for us from then on.
            lockstep: config.lockstep.then(|| Lockstep::new(&node)).transpose()?,
            _alive: node.declare_alive()?,
            schedule: ChunkSchedule::new(config.n_action_steps).with_blending(config.blend_rows),
            config,
            node,
        })
    }

    pub fn counters(&self) -> Counters {
        self.schedule.counters()
    }

    pub fn timing(&self) -> &PlayTiming {
        &self.timing
    }

    /// One policy period at `now`: take in the chunks that arrived, play the action due.
    pub fn tick(&mut self, now: Time) -> Result<()> {
        self.period(now, now, Time::ZERO)
    }

    /// One period of the schedule at `now`, commands stamped `stamp`; chunks stamped before `episode_start`
    /// were computed for an earlier scene and are dropped.
    fn period(&mut self, now: Time, stamp: Time, episode_start: Time) -> Result<()> {
        self.period_with(now, stamp, episode_start, true)
    }

    /// As `period`; with `idle_counts` false, a period with no chunk in charge yet is idle, not an underrun.
    fn period_with(
        &mut self,
        now: Time,
        stamp: Time,
        episode_start: Time,
        idle_counts: bool,
    ) -> Result<()> {
        for received in self.chunks.drain() {
            if received.msg.header.stamp < episode_start {
                let message = "chunk computed before the scene was reset";
                self.report(now, Status::WARN, "chunk_from_old_episode", message);
                continue;
            }
            if let Err(refusal) = self.schedule.accept(&received.msg, now) {
                self.report(now, Status::WARN, "chunk_refused", &refusal.to_string());
            }
        }
        if !idle_counts && self.schedule.current_stamp().is_none() {
            return Ok(());
        }
        if let Some(due) = self.schedule.tick(now) {
            let (mut base, mut arm) = commands(&due.action, &self.config.source);
            base.header.stamp = stamp;
            arm.header.stamp = stamp;
            self.base.publish_stamped(&base)?;
            self.arm.publish_stamped(&arm)?;
            self.timing.played(&due, now.as_secs_f64());
        }
        Ok(())
    }

    /// Takes in the episode events: one that puts this executor's `source` in charge (START, HANDOVER)
    /// opens its episode, and chunks from observations before it no longer count; one that puts anybody
    /// else in charge (RESET, END, a handover away) leaves nothing to play until the next. Each clears the
    /// chunk in charge.
    fn follow_episodes(&mut self) {
        let events = self.events.drain();
        let any = !events.is_empty();
        for event in events {
            let e = &event.msg;
            let Some(in_charge) = bus::episode::puts_in_charge(e, &self.config.source) else {
                continue;
            };
            self.episode_start = if in_charge {
                e.header.stamp
            } else {
                Time::from_nanos(i64::MAX)
            };
            self.schedule.clear();
            self.timing.restart_path();
        }
        // The counters at each transition, so an operator reads an episode's exact figures at its END.
        if any {
            let now = self.node.clock().now();
            self.report(now, Status::OK, "counters", "");
        }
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
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .into_iter()
        .chain(self.timing.status_values())
        .map(|(key, value)| bus::msg::diagnostic_msgs::KeyValue { key, value })
        .collect();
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

    /// Follows the simulator's ticks until `stop`, answering each one (`bus::lockstep`); counters every
    /// period of simulated time.
    pub fn run_lockstep(&mut self, stop: &AtomicBool) -> Result<()> {
        let mut lockstep = self
            .lockstep
            .take()
            .context("the executor was not configured for lockstep")?;
        while !stop.load(Ordering::Relaxed) {
            let Some((tick, new_episode)) =
                lockstep.next_tick_in_episode(Duration::from_millis(100))
            else {
                continue;
            };
            let now = tick.header.stamp;
            // The simulator resets the scene between two ticks, at the earlier one's time, so a chunk stamped
            // at that instant was computed from the previous scene's last frame: the new episode starts just
            // after it (1 us covers the rounding of the tick arithmetic; frames are 100 ms apart).
            let episode_start = Time::from_nanos(
                now.as_nanos() - (tick.tick as f64 * tick.dt * 1e9).round() as i64 + 1_000,
            );
            if new_episode {
                self.schedule.clear();
                self.timing.restart_path();
            }
            // Before an episode's first chunk nothing is due (the policy has not seen a frame yet): an idle
            // period, not an underrun.
            let per = ticks_per_period(self.config.dt, tick.dt);
            if tick.tick % per == 1 % per {
                // The period opened by the frame one tick ago: the schedule runs at the frame's time.
                let frame_time = Time::from_nanos(now.as_nanos() - (tick.dt * 1e9).round() as i64);
                self.period_with(frame_time, now, episode_start, false)?;
                // Every period, so an evaluation reads exact counters at the end of each episode.
                self.report(now, Status::OK, "counters", "");
            }
            lockstep.ack(&tick)?;
        }
        Ok(())
    }

    /// Plays on the node's clock (wall time) until `stop`: wakes at the next due instant of the chunk in
    /// charge or when a chunk arrives, whichever comes first; counters every second.
    pub fn run(&mut self, stop: &AtomicBool) -> Result<()> {
        /// Longest sleep: how soon a chunk after an idle spell, or `stop`, is noticed.
        const IDLE_WAIT: Duration = Duration::from_millis(5);
        let mut last_report = std::time::Instant::now();
        // The instant the next row is due (None: no chunk in charge, nothing to wait for).
        let mut next: Option<Time> = None;
        let clock = self.node.clock().clone();
        while !stop.load(Ordering::Relaxed) {
            let wait = next.map_or(IDLE_WAIT, |t| {
                Duration::from_secs_f64(t.seconds_since(clock.now()).clamp(0.0, 0.005))
            });
            std::thread::sleep(wait);
            self.follow_episodes();
            let now = clock.now();
            let idle = self.schedule.current_stamp().is_none();
            let due = next.is_some_and(|t| now >= t);
            // A chunk after an idle spell plays at once (the start of an episode); otherwise rows go out on
            // their due instants, the newest chunk in charge at each.
            if idle || due {
                let episode_start = self.episode_start;
                self.period_with(now, now, episode_start, false)?;
            }
            if self.schedule.current_stamp().is_none() {
                next = None;
            } else if idle || due || next.is_none() {
                next = self.schedule.next_period_after(now);
            }
            if last_report.elapsed() >= Duration::from_secs(1) {
                self.report(now, Status::OK, "counters", "");
                last_report = std::time::Instant::now();
            }
        }
        Ok(())
    }
}
