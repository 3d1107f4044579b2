//! `replay bag`: the robot's topics as a ROS 2 bag in MCAP, for Foxglove and `ros2 bag` (mcap storage).
//!
//! Every topic is written as its ROS 2 message: channels named by the bus key (`/tidybot/arm/state`),
//! message encoding `cdr` (our payloads are ROS 2 CDR already, so each message is written as it travelled),
//! schemas in rosbag2's `ros2msg` form built from `bus/msg/` (`bus::msg::ros2msg_schema`). Log time is when
//! the bag received the message, publish time its header stamp, both on the robot's clock.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use bus::msg::sensor_msgs::Image;
use bus::msg::tidybot_msgs::{
    ActionChunk, ArmCommand, ArmState, BaseCommand, BaseState, EStop, EpisodeEvent,
};
use bus::msg::Message;
use bus::{Camera, Delivery, Node, Subscriber};
use serde::Serialize;

/// The identity the bag subscribes as: a viewer's (it reads, never publishes).
pub const NODE_NAME: &str = "viewer";

/// What a finished bag holds.
#[derive(Debug, Clone, Serialize)]
pub struct BagSummary {
    /// Messages per topic.
    pub topics: BTreeMap<String, u64>,
    pub messages: u64,
}

/// An MCAP file being written: one schema per type, one channel per topic.
pub(crate) struct BagWriter {
    mcap: mcap::Writer<BufWriter<File>>,
    schemas: BTreeMap<&'static str, u16>,
    channels: BTreeMap<String, (u16, u32)>,
}

impl BagWriter {
    pub(crate) fn create(path: &Path) -> Result<Self> {
        let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
        // Uncompressed chunks: every reader opens them without a codec.
        let mcap = mcap::WriteOptions::new()
            .compression(None)
            .profile("ros2")
            .create(BufWriter::new(file))?;
        Ok(Self {
            mcap,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
        })
    }

    /// `msg` on topic `/key`, logged at `received`.
    pub(crate) fn write<M: Message>(
        &mut self,
        key: &str,
        msg: &M,
        received: bus::Time,
    ) -> Result<()> {
        let schema = match self.schemas.get(M::TYPE_NAME) {
            Some(&id) => id,
            None => {
                let text = bus::msg::ros2msg_schema(M::TYPE_NAME)?;
                let id = self
                    .mcap
                    .add_schema(M::TYPE_NAME, "ros2msg", text.as_bytes())?;
                self.schemas.insert(M::TYPE_NAME, id);
                id
            }
        };
        let topic = format!("/{key}");
        let (channel, sequence) = match self.channels.get_mut(&topic) {
            Some(entry) => {
                entry.1 += 1;
                *entry
            }
            None => {
                let id = self
                    .mcap
                    .add_channel(schema, &topic, "cdr", &BTreeMap::new())?;
                self.channels.insert(topic.clone(), (id, 0));
                (id, 0)
            }
        };
        let nanos = |t: bus::Time| t.as_nanos().max(0) as u64;
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence,
            log_time: nanos(received),
            publish_time: nanos(msg.header().stamp),
        };
        self.mcap
            .write_to_known_channel(&header, &bus::cdr::encode(msg)?)?;
        Ok(())
    }
}

impl BagWriter {
    /// Completes the file (its summary and footer); what it holds, per topic.
    pub(crate) fn finish(mut self) -> Result<BagSummary> {
        self.mcap.finish()?;
        let topics: BTreeMap<String, u64> = self
            .channels
            .iter()
            .map(|(topic, (_, last))| (topic.clone(), u64::from(*last) + 1))
            .collect();
        Ok(BagSummary {
            messages: topics.values().sum(),
            topics,
        })
    }
}

/// One subscription whose messages go into the bag.
trait Tap {
    fn drain_into(&self, bag: &mut BagWriter, now: bus::Time) -> Result<()>;
}

impl<M: Message> Tap for Subscriber<M> {
    fn drain_into(&self, bag: &mut BagWriter, now: bus::Time) -> Result<()> {
        for r in self.drain() {
            bag.write(&r.key, &r.msg, now)?;
        }
        Ok(())
    }
}

/// Records the robot's topics into `out` until `stop` is set or `duration` has passed.
pub fn record(
    node: &Node,
    out: &Path,
    duration: Option<Duration>,
    stop: &AtomicBool,
) -> Result<BagSummary> {
    let keys = node.keys().clone();
    let deep = Delivery::Fifo(1024);
    let taps: Vec<Box<dyn Tap>> = vec![
        Box::new(node.subscriber::<Image>(&keys.camera_image(Camera::Base), deep)?),
        Box::new(node.subscriber::<Image>(&keys.camera_image(Camera::Wrist), deep)?),
        Box::new(node.subscriber::<BaseState>(&keys.base_state(), deep)?),
        Box::new(node.subscriber::<ArmState>(&keys.arm_state(), deep)?),
        Box::new(node.subscriber::<BaseCommand>(&keys.base_cmd_any(), deep)?),
        Box::new(node.subscriber::<ArmCommand>(&keys.arm_cmd_any(), deep)?),
        Box::new(node.subscriber::<ActionChunk>(&keys.policy_chunk(), deep)?),
        Box::new(node.subscriber::<EpisodeEvent>(&keys.episode_event(), deep)?),
        Box::new(node.subscriber::<EStop>(&keys.estop(), deep)?),
    ];
    let mut bag = BagWriter::create(out)?;
    let until = duration.map(|d| Instant::now() + d);
    loop {
        let done = stop.load(Ordering::Relaxed) || until.is_some_and(|u| Instant::now() >= u);
        let now = node.clock().now();
        for tap in &taps {
            tap.drain_into(&mut bag, now)?;
        }
        if done {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    bag.finish()
}
