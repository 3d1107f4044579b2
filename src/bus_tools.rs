//! Bus tools as separate processes: a sequenced sender and receiver (the cross-process soak test) and an echo
//! node (the far end of the latency benchmark).

use std::time::{Duration, Instant};

use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{bail, Context, Result};
use bus::msg::sensor_msgs::{Image, JointState};
use bus::msg::tidybot_msgs::BaseCommand;
use bus::{Delivery, Message, Node, Publisher, Qos, SessionConfig, Subscriber};
use clap::{Args, Subcommand};

pub const RECV_NODE: &str = "bus-recv";
pub const ECHO_NODE: &str = "bus-echo";
/// The node name of `stack bus bench`, which drives the echo.
pub const BENCH_NODE: &str = "bus-bench";

#[derive(Subcommand)]
pub enum BusCommand {
    /// Publish COUNT sequenced JointState messages on <robot>/bench/<topic>, once the receiver is alive.
    Send(SendArgs),
    /// Receive until COUNT messages arrived (or TIMEOUT seconds pass without one); print one JSON line of counts.
    Recv(RecvArgs),
    /// Echo <robot>/bench/{image,command}/ping back on .../pong until the benchmark node leaves.
    Echo(EchoArgs),
    /// Relay TCP with a one-way delay and jitter each way (a slow link where the kernel has no netem).
    DelayProxy(crate::delay_proxy::DelayProxyArgs),
}

#[derive(Args)]
pub struct SendArgs {
    #[command(flatten)]
    session: SessionConfig,
    #[arg(long, default_value_t = 10_000)]
    count: u64,
    #[arg(long, default_value = "soak")]
    topic: String,
    /// Node whose liveliness token must appear before sending.
    #[arg(long, default_value = RECV_NODE)]
    wait_for: String,
    #[arg(long, default_value_t = 30.0)]
    wait_timeout_s: f64,
}

#[derive(Args)]
pub struct RecvArgs {
    #[command(flatten)]
    session: SessionConfig,
    #[arg(long, default_value_t = 10_000)]
    count: u64,
    #[arg(long, default_value = "soak")]
    topic: String,
    /// Give up after this many seconds without a message.
    #[arg(long, default_value_t = 30.0)]
    timeout_s: f64,
    /// Receive queue length (FIFO: nothing is overwritten; overflow is counted as dropped).
    #[arg(long, default_value_t = 65_536)]
    queue: usize,
}

#[derive(Args)]
pub struct EchoArgs {
    #[command(flatten)]
    session: SessionConfig,
    /// Exit when this node's liveliness token disappears.
    #[arg(long, default_value = BENCH_NODE)]
    follow: String,
    /// Exit after this long in any case.
    #[arg(long, default_value_t = 300.0)]
    max_seconds: f64,
}

pub fn run(cmd: BusCommand) -> Result<()> {
    match cmd {
        BusCommand::Send(a) => send(a),
        BusCommand::Recv(a) => recv(a),
        BusCommand::Echo(a) => echo(a),
        BusCommand::DelayProxy(a) => crate::delay_proxy::serve(&a),
    }
}

/// The soak message for sequence number `seq`: its content encodes the number, so the receiver can check
/// that payloads and sequence numbers agree.
fn soak_message(seq: u64) -> JointState {
    JointState {
        name: bus::layout::STATE_NAMES[..7]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        position: (0..7).map(|j| (seq * 7 + j) as f64).collect(),
        ..Default::default()
    }
}

fn send(a: SendArgs) -> Result<()> {
    let node = Node::open("bus-send", &a.session)?;
    let key = node.keys().topic("bench", &a.topic)?;
    let watch = node.watch_alive()?;
    if !watch.wait_for(&a.wait_for, true, Duration::from_secs_f64(a.wait_timeout_s)) {
        bail!(
            "{} did not appear within {} s",
            a.wait_for,
            a.wait_timeout_s
        );
    }
    let publisher = node
        .publisher::<JointState>(&key, Qos::STREAM)?
        .with_frame_id("base_link");
    let start = Instant::now();
    for seq in 0..a.count {
        let used = publisher.publish(&mut soak_message(seq))?;
        debug_assert_eq!(used, seq);
    }
    println!(
        "{}",
        serde_json::json!({"node": "bus-send", "sent": a.count, "seconds": start.elapsed().as_secs_f64()})
    );
    // Keep the session up until the receiver has everything (it leaves when done), so nothing queued in
    // this process is lost when it exits.
    watch.wait_for(
        &a.wait_for,
        false,
        Duration::from_secs_f64(a.wait_timeout_s),
    );
    Ok(())
}

fn recv(a: RecvArgs) -> Result<()> {
    let node = Node::open(RECV_NODE, &a.session)?;
    let key = node.keys().topic("bench", &a.topic)?;
    let sub = node.subscriber::<JointState>(&key, Delivery::Fifo(a.queue))?;
    let alive = node.declare_alive()?;
    let (mut received, mut mismatches) = (0u64, 0u64);
    let (mut first_seq, mut last_seq) = (None, None);
    let mut start = None;
    while received < a.count {
        let Some(r) = sub.recv_timeout(Duration::from_secs_f64(a.timeout_s)) else {
            break;
        };
        start.get_or_insert_with(Instant::now);
        received += 1;
        let seq = r.meta.map(|m| m.seq);
        first_seq = first_seq.or(seq);
        last_seq = seq;
        if seq.map(soak_message).map(|m| m.position) != Some(r.msg.position) {
            mismatches += 1;
        }
    }
    drop(alive);
    let stats = sub.stats();
    println!(
        "{}",
        serde_json::json!({
            "node": RECV_NODE,
            "expected": a.count,
            "received": received,
            "first_seq": first_seq,
            "last_seq": last_seq,
            "content_mismatches": mismatches,
            "stats": stats,
            "seconds": start.map(|s| s.elapsed().as_secs_f64()),
        })
    );
    if received < a.count {
        bail!("received {received} of {} messages", a.count);
    }
    Ok(())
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

fn echo(a: EchoArgs) -> Result<()> {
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
