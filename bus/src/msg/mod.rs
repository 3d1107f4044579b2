//! Message types. Each mirrors a ROS 2 message definition field for field, in the same order, so any CDR
//! library can decode our topics from the `.msg` files in `bus/msg/` alone: the standard definition where one
//! exists (`std_msgs`, `geometry_msgs`, `sensor_msgs`, `diagnostic_msgs`, `trajectory_msgs`), a project one (`tidybot_msgs`)
//! otherwise.

pub mod diagnostic_msgs;
pub mod geometry_msgs;
pub mod sensor_msgs;
pub mod std_msgs;
pub mod tidybot_msgs;
pub mod trajectory_msgs;
pub mod type_hash;

use serde::de::DeserializeOwned;
use serde::Serialize;

pub use std_msgs::Header;

/// A message that can travel on its own on a topic: it has a ROS 2 type name and a header.
pub trait Message: Serialize + DeserializeOwned + Send + 'static {
    /// The ROS 2 type name, `package/msg/Name`.
    const TYPE_NAME: &'static str;

    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;

    /// Invariants that CDR cannot express (lengths that must agree). Checked on every decode, so a receiver
    /// never sees a structurally impossible message. Range checks on values (NaN targets, limits) are the
    /// receiving node's job, because it must report them on its status topic.
    fn validate(&self) -> Result<(), String> {
        Ok(())
    }
}

/// Implements [`Message`] for a struct with a `header: Header` field.
macro_rules! impl_message {
    ($ty:ty, $name:literal) => {
        impl_message!($ty, $name, |_: &$ty| Ok(()));
    };
    ($ty:ty, $name:literal, $validate:expr) => {
        impl $crate::msg::Message for $ty {
            const TYPE_NAME: &'static str = $name;
            fn header(&self) -> &$crate::msg::Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut $crate::msg::Header {
                &mut self.header
            }
            fn validate(&self) -> Result<(), String> {
                let check: fn(&$ty) -> Result<(), String> = $validate;
                check(self)
            }
        }
    };
}
pub(crate) use impl_message;

/// Defines [`ALL_TYPES`] and [`DEFINITIONS`] from one list of type names, each `.msg` file compiled in.
macro_rules! message_types {
    ($($name:literal),* $(,)?) => {
        /// Every ROS 2 type this crate defines, top-level messages and the types nested in them, with the path
        /// of its `.msg` file below `bus/msg/`.
        pub const ALL_TYPES: [&str; [$($name),*].len()] = [$($name),*];

        /// Each type of [`ALL_TYPES`] with its `.msg` text, compiled into the binary (a deployed robot has
        /// no source tree).
        pub const DEFINITIONS: [(&str, &str); ALL_TYPES.len()] =
            [$(($name, include_str!(concat!("../../msg/", $name, ".msg")))),*];
    };
}

message_types![
    "builtin_interfaces/msg/Time",
    "std_msgs/msg/Header",
    "geometry_msgs/msg/Point",
    "geometry_msgs/msg/Quaternion",
    "geometry_msgs/msg/Pose",
    "geometry_msgs/msg/PoseStamped",
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/JointState",
    "builtin_interfaces/msg/Duration",
    "trajectory_msgs/msg/JointTrajectoryPoint",
    "trajectory_msgs/msg/JointTrajectory",
    "diagnostic_msgs/msg/KeyValue",
    "tidybot_msgs/msg/BaseState",
    "tidybot_msgs/msg/BaseCommand",
    "tidybot_msgs/msg/ArmState",
    "tidybot_msgs/msg/ArmCommand",
    "tidybot_msgs/msg/ActionChunk",
    "tidybot_msgs/msg/EpisodeEvent",
    "tidybot_msgs/msg/EStop",
    "tidybot_msgs/msg/Status",
    "tidybot_msgs/msg/SimReset",
    "tidybot_msgs/msg/SimEpisode",
    "tidybot_msgs/msg/SimTick",
    "tidybot_msgs/msg/SimAck",
];

/// The `.msg` text of one of our types.
pub fn definition(type_name: &str) -> Option<&'static str> {
    DEFINITIONS
        .iter()
        .find(|(name, _)| *name == type_name)
        .map(|(_, text)| *text)
}

/// `type_name`'s schema as rosbag2 writes it into MCAP (`ros2msg` encoding): its `.msg` text, then for each
/// type it refers to a line of 80 `=`, `MSG: pkg/Name` and that type's text.
pub fn ros2msg_schema(type_name: &str) -> Result<String, type_hash::TypeHashError> {
    let text = |name: &str| {
        definition(name).ok_or_else(|| type_hash::TypeHashError::Unknown(name.to_string()))
    };
    let mut schema = text(type_name)?.trim_end().to_string();
    for dependency in type_hash::referenced_types(type_name, definition)? {
        let short = dependency.replacen("/msg/", "/", 1);
        schema.push_str(&format!("\n{}\nMSG: {short}\n", "=".repeat(80)));
        schema.push_str(text(&dependency)?.trim_end());
    }
    schema.push('\n');
    Ok(schema)
}

/// The RIHS01 type hash ROS 2 gives `type_name` (one of [`ALL_TYPES`]), as rmw_zenoh puts it in key
/// expressions.
pub fn ros2_type_hash(type_name: &str) -> Result<String, type_hash::TypeHashError> {
    type_hash::type_hash(type_name, definition)
}

/// Path of a type's `.msg` file relative to `bus/msg/` (`sensor_msgs/msg/Image` -> `sensor_msgs/msg/Image.msg`).
pub fn msg_file(type_name: &str) -> String {
    format!("{type_name}.msg")
}

/// The directory holding the `.msg` files in the source tree.
pub fn msg_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("msg")
}
