//! rmw_zenoh's wire format, so ROS 2 nodes on `rmw_zenoh_cpp` and ours see each other (`--ros2`): data key
//! expressions ([`names`]), the per-sample attachment ([`attachment`]), and the liveliness tokens of ROS 2's
//! graph ([`graph`]), each written from rmw_zenoh's own source (`rmw_zenoh_cpp/src/detail/`:
//! `liveliness_utils.cpp`, `attachment_helpers.cpp`, `qos.cpp`, `type_support_common.cpp`; rolling, as
//! jazzy and kilted). Payloads were already ROS 2 CDR.
//!
//! What stays ours in ROS 2 mode: services (`sim/reset`, `policy/info`, ...: queryables on our keys, not
//! ROS 2 services), our own `<robot>/alive/<node>` tokens (what the daemons watch), and the access control.

pub mod attachment;
pub mod graph;
pub mod names;
pub mod presence;

/// ROS 2 mode of a session: the domain (`ROS_DOMAIN_ID`) every key is prefixed with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ros2 {
    pub domain: u32,
}
