//! Typed publishers and subscribers: CDR payloads with a typed Zenoh encoding, headers stamped on send,
//! sequence numbers and counters on receive.

mod inbox;
pub mod meta;
mod stats;

use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use zenoh::bytes::Encoding;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::Wait;

pub use inbox::Delivery;
pub(crate) use inbox::Inbox;
pub use meta::StreamMeta;
pub use stats::StatsSnapshot;
use stats::{BurstLog, StreamStats};

use crate::cdr::{self, DecodeError};
use crate::clock::Clock;
use crate::error::BusError;
use crate::msg::Message;
use crate::ros2::graph::{Durability, EntityKind, History, QosProfile, Reliability};
use crate::ros2::presence::{wire, Endpoint, GraphNode};

/// How samples of a topic travel. Commands and the e-stop go on a higher priority than images (one priority
/// is one pipeline in Zenoh, so a burst of images cannot delay a stop).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Block: never drop (backpressure to the sender). Drop: sensor data, the newest matters.
    pub congestion: CongestionControl,
    pub priority: Priority,
    /// Send at once, without batching.
    pub express: bool,
}

impl Qos {
    /// Commands, e-stop, episode control: reliable, first in line, unbatched.
    pub const COMMAND: Qos = Qos {
        congestion: CongestionControl::Block,
        priority: Priority::InteractiveHigh,
        express: true,
    };
    /// The e-stop: reliable, unbatched, and alone on the highest priority, so no flood of commands or
    /// anything else on a link can queue ahead of it.
    pub const ESTOP: Qos = Qos {
        congestion: CongestionControl::Block,
        priority: Priority::RealTime,
        express: true,
    };
    /// State and chunk streams: every sample delivered.
    pub const STREAM: Qos = Qos {
        congestion: CongestionControl::Block,
        priority: Priority::DataHigh,
        express: false,
    };
    /// A control loop's state stream on the wall clock: as `STREAM`, but dropped under congestion. A
    /// subscriber that stops reading (a stopped viewer on the router) backs up Zenoh's queues; with `Block`
    /// the loop's next publication would wait for it, and the loop with it. The next period's state
    /// supersedes a dropped one.
    pub const STATE: Qos = Qos {
        congestion: CongestionControl::Drop,
        priority: Priority::DataHigh,
        express: false,
    };

    /// The QoS of a control loop's state stream: every sample when lock-stepped (the nodes stepping with it
    /// wait for each tick's state), else droppable (`STATE`), so the loop never waits on a subscriber.
    pub const fn state_stream(lockstep: bool) -> Qos {
        if lockstep {
            Qos::STREAM
        } else {
            Qos::STATE
        }
    }
    /// Camera images: droppable under congestion, lowest of the three.
    pub const SENSOR: Qos = Qos {
        congestion: CongestionControl::Drop,
        priority: Priority::Data,
        express: false,
    };
    /// Camera images when every frame counts (a lock-stepped simulation): as `SENSOR`, never dropped.
    pub const SENSOR_RELIABLE: Qos = Qos {
        congestion: CongestionControl::Block,
        priority: Priority::Data,
        express: false,
    };
    /// The simulated clock: reliable and last in line. Zenoh sends a link's higher priorities first, so
    /// everything put on a link before a tick (states, images, a chunk routed through the simulator's
    /// router) reaches the receiver before the tick does; lock-stepped nodes rely on that order.
    pub const CLOCK: Qos = Qos {
        congestion: CongestionControl::Block,
        priority: Priority::Background,
        express: true,
    };

    /// How a ROS 2 tool should read this publisher's QoS: what blocks never drops (reliable, every sample
    /// kept); what drops is sensor data (best effort, the newest few, as rclcpp's `SensorDataQoS`).
    fn ros2_profile(&self) -> QosProfile {
        match self.congestion {
            CongestionControl::Drop => QosProfile {
                reliability: Reliability::BestEffort,
                durability: Durability::Volatile,
                history: History::KeepLast,
                depth: 5,
            },
            _ => QosProfile {
                history: History::KeepAll,
                ..QosProfile::DEFAULT
            },
        }
    }
}

/// How a CDR encoding with a type name starts, as Zenoh prints it.
const CDR_WITH_SCHEMA: &str = "application/cdr;";

/// The Zenoh encoding of a message type: `application/cdr;<ROS 2 type name>`.
pub fn encoding_of<M: Message>() -> Encoding {
    Encoding::APPLICATION_CDR.with_schema(M::TYPE_NAME)
}

/// Publishes messages of one type on one key.
pub struct Publisher<M: Message> {
    inner: zenoh::pubsub::Publisher<'static>,
    /// Our key (in ROS 2 mode the data key differs).
    key: String,
    clock: Arc<dyn Clock>,
    frame_id: String,
    /// Its GID in every sample's attachment, and its graph token in ROS 2 mode.
    endpoint: Endpoint,
    next_seq: AtomicU64,
    _type: PhantomData<fn(M)>,
}

impl<M: Message> Publisher<M> {
    pub(crate) fn declare(
        session: &zenoh::Session,
        key: &str,
        qos: Qos,
        clock: Arc<dyn Clock>,
        graph: Option<&GraphNode>,
    ) -> Result<Self, BusError> {
        let (wire_key, endpoint) = wire(graph, EntityKind::Publisher, key, M::TYPE_NAME, || {
            qos.ros2_profile()
        })?;
        let inner = session
            .declare_publisher(wire_key.clone())
            .encoding(encoding_of::<M>())
            .congestion_control(qos.congestion)
            .priority(qos.priority)
            .express(qos.express)
            .wait()
            .map_err(|e| BusError::zenoh("declare publisher", &wire_key, e))?;
        Ok(Self {
            inner,
            key: key.to_string(),
            clock,
            frame_id: String::new(),
            endpoint,
            next_seq: AtomicU64::new(0),
            _type: PhantomData,
        })
    }

    /// Frame id written into headers that have none.
    pub fn with_frame_id(mut self, frame_id: impl Into<String>) -> Self {
        self.frame_id = frame_id.into();
        self
    }

    pub fn key(&self) -> &str {
        &self.key
    }

    /// Stamps the header with the clock's time (and the publisher's frame id if it has none), then sends.
    /// Returns the sequence number used.
    pub fn publish(&self, msg: &mut M) -> Result<u64, BusError> {
        let header = msg.header_mut();
        header.stamp = self.clock.now();
        if header.frame_id.is_empty() {
            header.frame_id.clone_from(&self.frame_id);
        }
        self.publish_stamped(msg)
    }

    /// Publishes `msg` (stamped anew each time) every `period` for `duration`, as a teleoperator or a test
    /// streams a held command; returns how many were sent.
    pub fn repeat(
        &self,
        msg: &M,
        period: std::time::Duration,
        duration: std::time::Duration,
    ) -> Result<u64, BusError>
    where
        M: Clone,
    {
        let start = Instant::now();
        let mut sent = 0;
        while start.elapsed() < duration {
            self.publish(&mut msg.clone())?;
            sent += 1;
            std::thread::sleep(period);
        }
        Ok(sent)
    }

    /// Sends with the header as it is: for data whose stamp is not "now" (a chunk carries the stamp of the
    /// observation it was computed from).
    pub fn publish_stamped(&self, msg: &M) -> Result<u64, BusError> {
        let payload = cdr::encode(msg)?;
        let seq = self.next_seq.fetch_add(1, Ordering::Relaxed);
        let meta = StreamMeta {
            seq,
            source: self.endpoint.gid,
            sent: self.clock.now(),
        };
        self.inner
            .put(payload)
            .attachment(meta.to_bytes().to_vec())
            .wait()
            .map_err(|e| BusError::zenoh("put", self.inner.key_expr().as_str(), e))?;
        Ok(seq)
    }
}

/// A decoded sample and where it came from.
#[derive(Debug, Clone)]
pub struct Received<M> {
    pub msg: M,
    /// `None` for samples from publishers that do not attach our stream metadata.
    pub meta: Option<StreamMeta>,
    pub key: String,
    /// When this process decoded it (for latency measurements on one machine).
    pub arrived: Instant,
}

/// Receives messages of one type; never panics and never blocks Zenoh's receive thread.
pub struct Subscriber<M: Message> {
    _inner: zenoh::pubsub::Subscriber<()>,
    _endpoint: Endpoint,
    inbox: Arc<Inbox<Received<M>>>,
    stats: Arc<StreamStats>,
}

impl<M: Message> Subscriber<M> {
    pub(crate) fn declare(
        session: &zenoh::Session,
        key: &str,
        delivery: Delivery,
        graph: Option<&GraphNode>,
    ) -> Result<Self, BusError> {
        Self::declare_classed(
            session,
            key,
            delivery,
            |r: &Received<M>| r.key.as_str(),
            graph,
        )
    }

    /// As [`Self::declare`], [`Delivery::NewestPerKey`] keeping the newest of each class `class_of` names
    /// instead of each key (the e-stop: engages never pushed out by a flood of anything else).
    pub(crate) fn declare_classed(
        session: &zenoh::Session,
        key: &str,
        delivery: Delivery,
        class_of: fn(&Received<M>) -> &str,
        graph: Option<&GraphNode>,
    ) -> Result<Self, BusError> {
        let (wire_key, endpoint) =
            wire(graph, EntityKind::Subscription, key, M::TYPE_NAME, || {
                QosProfile {
                    depth: delivery.depth(),
                    ..QosProfile::DEFAULT
                }
            })?;
        let ros2 = graph.is_some();
        let inbox = Arc::new(Inbox::keyed(delivery, class_of));
        let stats = Arc::new(StreamStats::default());
        let burst = BurstLog::new(Duration::from_secs(1));
        let expected_encoding = encoding_of::<M>().to_string();
        let (q, s) = (inbox.clone(), stats.clone());
        let inner = session
            .declare_subscriber(wire_key.clone())
            .callback(
                move |sample: Sample| match decode_sample::<M>(&sample, &expected_encoding) {
                    Ok(msg) => {
                        let meta = match sample.attachment() {
                            None => {
                                s.unsequenced();
                                None
                            }
                            Some(a) => {
                                let meta = StreamMeta::from_bytes(&a.to_bytes());
                                match meta {
                                    Some(m) => s.sequence(m.source, m.seq),
                                    None => s.bad_attachment(),
                                }
                                meta
                            }
                        };
                        s.received();
                        let sample_key = sample.key_expr().as_str();
                        let key = if ros2 {
                            crate::ros2::names::key_of_data_key(sample_key).unwrap_or(sample_key)
                        } else {
                            sample_key
                        };
                        let item = Received {
                            msg,
                            meta,
                            key: key.to_string(),
                            arrived: Instant::now(),
                        };
                        if q.push(item) {
                            s.dropped();
                        }
                    }
                    Err(err) => {
                        s.decode_error();
                        if let Some(suppressed) = burst.should_log() {
                            tracing::warn!(
                                key = %sample.key_expr(),
                                suppressed,
                                "dropping a payload that does not decode: {err}"
                            );
                        }
                    }
                },
            )
            .wait()
            .map_err(|e| BusError::zenoh("declare subscriber", &wire_key, e))?;
        Ok(Self {
            _inner: inner,
            _endpoint: endpoint,
            inbox,
            stats,
        })
    }

    pub fn recv_timeout(&self, timeout: Duration) -> Option<Received<M>> {
        self.inbox.recv_timeout(timeout)
    }

    pub fn try_recv(&self) -> Option<Received<M>> {
        self.inbox.try_recv()
    }

    /// Everything queued, oldest first.
    pub fn drain(&self) -> Vec<Received<M>> {
        self.inbox.drain()
    }

    /// The newest queued sample, discarding older ones.
    pub fn latest(&self) -> Option<Received<M>> {
        self.inbox.drain().pop()
    }

    /// The newest queued sample or, with none queued, the next one to arrive within `timeout`: a fresh
    /// sample from a periodic publisher even when a loaded machine delays it past its period.
    pub fn latest_within(&self, timeout: Duration) -> Option<Received<M>> {
        self.latest().or_else(|| self.recv_timeout(timeout))
    }

    pub fn stats(&self) -> StatsSnapshot {
        self.stats.snapshot()
    }

    /// With [`Delivery::NewestPerKey`], how many samples of each key this subscriber dropped so far (one
    /// source per key: whose flood it was). Empty with the other deliveries.
    pub fn dropped_per_key(&self) -> std::collections::BTreeMap<String, u64> {
        self.inbox.drops_per_key()
    }
}

/// A typed CDR payload of a different type on our key is an error, not a guess. Payloads without a schema
/// (foreign publishers) are decoded as `M`.
fn decode_sample<M: Message>(sample: &Sample, expected: &str) -> Result<M, DecodeError> {
    let encoding = sample.encoding().to_string();
    if encoding != expected && encoding.starts_with(CDR_WITH_SCHEMA) {
        return Err(DecodeError::WrongType {
            expected: M::TYPE_NAME,
            got: encoding,
        });
    }
    cdr::decode::<M>(&sample.payload().to_bytes())
}
