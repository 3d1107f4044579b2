//! Lock-stepping a node with the simulator (`sim serve --clock sim --lockstep NODE,...`).
//!
//! The simulator publishes a tick on `<robot>/sim/clock` after the tick's states and images, and does not step
//! again until each alive lock-stepped node has answered. A node answers a tick on `<robot>/sim/ack` once it
//! has taken in everything stamped at or before the tick and published what it sends in reply. Ticks and
//! answers travel last in line (`Qos::CLOCK`), so whatever a node published before its answer, and whatever
//! the simulator published before a tick, arrives before the tick itself: a chain of nodes (policy server ->
//! executor -> daemons) sees the same messages at the same simulated times however loaded the machine is.

use std::time::Duration;

use crate::error::BusError;
use crate::msg::tidybot_msgs::{SimAck, SimTick};
use crate::msg::Header;
use crate::node::Node;
use crate::pubsub::{Delivery, Publisher, Qos, Received, Subscriber};
use crate::time::Time;
use crate::Message;

/// A node's side of the lockstep: the ticks in order, and its answers.
pub struct Lockstep {
    name: String,
    ticks: Subscriber<SimTick>,
    acks: Publisher<SimAck>,
    /// The simulator's episode counter at the last tick taken by [`Lockstep::next_tick_in_episode`].
    episode: Option<u32>,
}

impl Lockstep {
    pub fn new(node: &Node) -> Result<Self, BusError> {
        let keys = node.keys();
        Ok(Self {
            name: node.name().to_string(),
            // Every tick matters: the simulator waits for our answer, so at most a few are ever queued.
            ticks: node.subscriber(&keys.sim_clock(), Delivery::Fifo(4096))?,
            acks: node.publisher(&keys.sim_ack(), Qos::CLOCK)?,
            episode: None,
        })
    }

    /// The next tick and whether it is the first this node sees of a new scene (the simulator's episode
    /// counter moved): the point where a node drops the history of the last episode.
    pub fn next_tick_in_episode(&mut self, timeout: Duration) -> Option<(SimTick, bool)> {
        let tick = self.next_tick(timeout)?;
        let new_episode = self.episode != Some(tick.episode);
        self.episode = Some(tick.episode);
        Some((tick, new_episode))
    }

    /// The next tick, oldest first (None when none comes within `timeout`).
    pub fn next_tick(&self, timeout: Duration) -> Option<SimTick> {
        self.ticks.recv_timeout(timeout).map(|r| r.msg)
    }

    /// Says this node is done with `tick`.
    pub fn ack(&self, tick: &SimTick) -> Result<(), BusError> {
        let ack = SimAck {
            header: Header::new(tick.header.stamp, "sim"),
            node: self.name.clone(),
            tick: tick.tick,
        };
        self.acks.publish_stamped(&ack).map(|_| ())
    }
}

/// Ticks of the policy period: the tick count since the episode's reset that starts each period, with the
/// simulator's camera frames on ticks `0 mod ticks_per_period`.
pub fn ticks_per_period(period_s: f64, tick_dt: f64) -> u64 {
    ((period_s / tick_dt.max(1e-9)).round() as u64).max(1)
}

/// The newest sample of a stream, kept after it is read (a subscriber's `latest` takes it away).
pub struct Newest<M: Message> {
    subscriber: Subscriber<M>,
    newest: Option<Received<M>>,
}

/// A stamped message (every message on the bus has a header).
pub trait Stamped {
    fn stamp(&self) -> Time;
}

impl<M: Message> Newest<M> {
    pub fn new(subscriber: Subscriber<M>) -> Self {
        Self {
            subscriber,
            newest: None,
        }
    }

    /// Takes in what arrived; returns the newest sample so far.
    pub fn get(&mut self) -> Option<&M> {
        if let Some(r) = self.subscriber.latest() {
            self.newest = Some(r);
        }
        self.newest.as_ref().map(|r| &r.msg)
    }

    /// Forgets the sample kept (a new episode).
    pub fn clear(&mut self) {
        self.subscriber.drain();
        self.newest = None;
    }
}

impl<M: Message + Stamped> Newest<M> {
    /// Waits (wall time, at most `timeout`) for a sample stamped at or after `t`; false if none came.
    pub fn wait_for_stamp(&mut self, t: Time, timeout: Duration) -> bool {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if self.get().is_some_and(|m| m.stamp() >= t) {
                return true;
            }
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return false;
            }
            if let Some(r) = self
                .subscriber
                .recv_timeout(left.min(Duration::from_millis(5)))
            {
                self.newest = Some(r);
            }
        }
    }
}

macro_rules! impl_stamped {
    ($($t:ty),*) => {$(
        impl Stamped for $t {
            fn stamp(&self) -> Time {
                self.header.stamp
            }
        }
    )*};
}

impl_stamped!(
    crate::msg::tidybot_msgs::BaseState,
    crate::msg::tidybot_msgs::ArmState,
    crate::msg::tidybot_msgs::ActionChunk,
    crate::msg::tidybot_msgs::BaseCommand,
    crate::msg::tidybot_msgs::ArmCommand,
    crate::msg::sensor_msgs::Image,
    SimTick
);

/// Commands held back until the first driver report stamped after them. A lock-stepped daemon answers each
/// tick's report; a command stamped at that tick may arrive just before or just after the daemon reads its
/// queue, so it takes effect at the next report either way. Off (everything passes at once) on the wall
/// clock, where stamps from other hosts need not be comparable with the driver's.
pub struct DeferredCommands<M> {
    enabled: bool,
    held: Vec<Received<M>>,
}

impl<M: Stamped> DeferredCommands<M> {
    pub fn new(enabled: bool) -> Self {
        Self {
            enabled,
            held: Vec::new(),
        }
    }

    /// The commands that take effect at a report stamped `now`, oldest first; newer ones wait.
    pub fn due(&mut self, arrived: Vec<Received<M>>, now: Time) -> Vec<Received<M>> {
        if !self.enabled {
            return arrived;
        }
        self.held.extend(arrived);
        let (due, later) = std::mem::take(&mut self.held)
            .into_iter()
            .partition(|r| r.msg.stamp() < now);
        self.held = later;
        due
    }

    /// Drops what is held (a new episode).
    pub fn clear(&mut self) {
        self.held.clear();
    }
}
