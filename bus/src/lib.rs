//! `bus`: the wire contract of the stack.
//!
//! - [`msg`]: message types mirroring ROS 2 definitions (`.msg` files in `bus/msg/`);
//! - [`cdr`]: CDR (XCDR1) encoding with the 4-byte encapsulation header, as ROS 2 puts it on the wire;
//! - [`keys`]: key expressions `<robot>/<part>/<topic>`;
//! - [`session`]: Zenoh sessions that stay on loopback unless told otherwise, over mutual TLS ([`security`],
//!   identities from [`pki`]; plain TCP only with `--insecure`, on loopback);
//! - [`Node`], [`Publisher`], [`Subscriber`]: typed pub/sub with stamps, sequence numbers and counters;
//! - [`percentiles`]: nearest-rank percentiles for benchmark tables;
//! - [`service`]: typed request/response on queryables, always with a timeout;
//! - [`liveliness`]: who is alive; [`clock`]: where stamps come from ([`sim_clock`]: the simulator's).
//! - [`lockstep`]: answering the simulated clock so results do not depend on load.
//! - [`refusals`]: a router's count of what its access control refused, on its status.
//! - [`ros2`]: rmw_zenoh's keys, attachment and graph tokens (`--ros2`), so ROS 2 nodes and ours meet;
//! - [`delay_proxy`]: a TCP relay that delays or partitions a link (slow links and partitions in tests).

pub mod acl;
pub mod cdr;
pub mod clock;
pub mod delay_proxy;
pub mod episode;
mod error;
pub mod files;
pub mod hub;
pub mod keys;
pub mod layout;
pub mod liveliness;
pub mod lockstep;
pub mod logging;
mod metrics;
pub mod msg;
mod node;
pub mod percentiles;
pub mod pki;
pub mod pubsub;
pub mod refusals;
pub mod ros2;
pub mod rotation;
mod router_report;
pub mod scratch_pki;
pub mod security;
pub mod service;
pub mod session;
pub mod shutdown;
pub mod sim_clock;
pub mod time;

pub use clock::{Clock, ManualClock, WallClock};
pub use error::BusError;
pub use keys::{Camera, Keys};
pub use msg::Message;
pub use node::Node;
pub use pubsub::{Delivery, Publisher, Qos, Received, StatsSnapshot, Subscriber};
pub use session::SessionConfig;
pub use time::Time;
