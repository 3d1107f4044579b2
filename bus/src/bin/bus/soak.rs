//! The cross-process soak test's two ends: a sender of sequenced JointState messages and a receiver that
//! counts what arrived, lost or changed.

use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use bus::msg::sensor_msgs::JointState;
use bus::{Delivery, Node, Qos, SessionConfig};
use clap::Args;

pub const SEND_NODE: &str = "bus-send";
pub const RECV_NODE: &str = "bus-recv";

/// What both ends agree on: the bus, how many messages, on which topic.
#[derive(Args)]
pub struct Soak {
    #[command(flatten)]
    pub session: SessionConfig,
    #[arg(long, default_value_t = 10_000)]
    count: u64,
    #[arg(long, default_value = "soak")]
    topic: String,
}

#[derive(Args)]
pub struct SendArgs {
    #[command(flatten)]
    soak: Soak,
    /// Node whose liveliness token must appear before sending.
    #[arg(long, default_value = RECV_NODE)]
    wait_for: String,
    #[arg(long, default_value_t = 30.0)]
    wait_timeout_s: f64,
}

#[derive(Args)]
pub struct RecvArgs {
    #[command(flatten)]
    soak: Soak,
    /// Give up after this many seconds without a message.
    #[arg(long, default_value_t = 30.0)]
    timeout_s: f64,
    /// Receive queue length (FIFO: nothing is overwritten; overflow is counted as dropped).
    #[arg(long, default_value_t = 65_536)]
    queue: usize,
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

pub fn send(a: SendArgs) -> Result<()> {
    let node = Node::open(SEND_NODE, &a.soak.session)?;
    let key = node.keys().topic("bench", &a.soak.topic)?;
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
    for seq in 0..a.soak.count {
        let used = publisher.publish(&mut soak_message(seq))?;
        debug_assert_eq!(used, seq);
    }
    println!(
        "{}",
        serde_json::json!({"node": SEND_NODE, "sent": a.soak.count, "seconds": start.elapsed().as_secs_f64()})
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

pub fn recv(a: RecvArgs) -> Result<()> {
    let node = Node::open(RECV_NODE, &a.soak.session)?;
    let key = node.keys().topic("bench", &a.soak.topic)?;
    let sub = node.subscriber::<JointState>(&key, Delivery::Fifo(a.queue))?;
    let alive = node.declare_alive()?;
    let (mut received, mut mismatches) = (0u64, 0u64);
    let (mut first_seq, mut last_seq) = (None, None);
    let mut start = None;
    while received < a.soak.count {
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
            "expected": a.soak.count,
            "received": received,
            "first_seq": first_seq,
            "last_seq": last_seq,
            "content_mismatches": mismatches,
            "stats": stats,
            "seconds": start.map(|s| s.elapsed().as_secs_f64()),
        })
    );
    if received < a.soak.count {
        bail!("received {received} of {} messages", a.soak.count);
    }
    Ok(())
}
