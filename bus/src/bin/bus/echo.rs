//! The far end of the latency benchmark: what arrives on `<robot>/bench/<probe>/ping` goes back out on
//! `.../pong`, decoded and re-encoded as a real node would, until the benchmark node leaves.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use bus::msg::sensor_msgs::Image;
use bus::msg::tidybot_msgs::BaseCommand;
use bus::{Delivery, Message, Node, Publisher, Qos, SessionConfig, Subscriber};
use clap::Args;

pub const ECHO_NODE: &str = "bus-echo";
/// The node name of `bus bench`, which drives the echo.
pub const BENCH_NODE: &str = "bus-bench";

#[derive(Args)]
pub struct EchoArgs {
    #[command(flatten)]
    pub session: SessionConfig,
    /// Exit when this node's liveliness token disappears.
    #[arg(long, default_value = BENCH_NODE)]
    follow: String,
    /// Exit after this long in any case.
    #[arg(long, default_value_t = 300.0)]
    max_seconds: f64,
}

/// The two payloads of the latency benchmark and their keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Probe {
    /// An 84x84 rgb8 camera image (~21 KB).
    Image,
    /// A base velocity command (~60 B).
    Command,
}

impl Probe {
    pub const ALL: [Probe; 2] = [Probe::Image, Probe::Command];

    pub fn name(self) -> &'static str {
        match self {
            Probe::Image => "image",
            Probe::Command => "command",
        }
    }

    pub fn ping_key(self, node: &Node) -> Result<String> {
        Ok(node
            .keys()
            .topic("bench", &format!("{}/ping", self.name()))?)
    }

    pub fn pong_key(self, node: &Node) -> Result<String> {
        Ok(node
            .keys()
            .topic("bench", &format!("{}/pong", self.name()))?)
    }

    pub fn qos(self) -> Qos {
        match self {
            Probe::Image => Qos::SENSOR,
            Probe::Command => Qos::COMMAND,
        }
    }
}

/// One direction of the echo: what arrives on the ping key goes back out on the pong key.
struct EchoPath<M: Message> {
    sub: Subscriber<M>,
    publisher: Publisher<M>,
}

impl<M: Message> EchoPath<M> {
    fn declare(node: &Node, probe: Probe) -> Result<Self> {
        Ok(Self {
            sub: node.subscriber::<M>(&probe.ping_key(node)?, Delivery::Fifo(1024))?,
            publisher: node.publisher::<M>(&probe.pong_key(node)?, probe.qos())?,
        })
    }

    /// Republishes every message unchanged (decoded and re-encoded, as a real node would) until `stop`.
    fn run(&self, stop: &AtomicBool) -> Result<()> {
        while !stop.load(Ordering::Relaxed) {
            if let Some(r) = self.sub.recv_timeout(Duration::from_millis(50)) {
                self.publisher.publish_stamped(&r.msg)?;
            }
        }
        Ok(())
    }
}

pub fn echo(a: EchoArgs) -> Result<()> {
    let node = Node::open(ECHO_NODE, &a.session)?;
    let watch = node.watch_alive()?;
    let image = EchoPath::<Image>::declare(&node, Probe::Image)?;
    let command = EchoPath::<BaseCommand>::declare(&node, Probe::Command)?;
    // Announced after the subscribers exist, so whoever waits for us can send at once.
    let _alive = node.declare_alive()?;
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        let loops = [s.spawn(|| image.run(&stop)), s.spawn(|| command.run(&stop))];
        // Stop when the node we serve is gone, if it never comes, or at the deadline.
        let deadline = Instant::now() + Duration::from_secs_f64(a.max_seconds);
        if watch.wait_for(&a.follow, true, Duration::from_secs(30)) {
            watch.wait_for(
                &a.follow,
                false,
                deadline.saturating_duration_since(Instant::now()),
            );
        }
        stop.store(true, Ordering::Relaxed);
        for l in loops {
            l.join().expect("echo loop panicked").context("echo")?;
        }
        Ok(())
    })
}
