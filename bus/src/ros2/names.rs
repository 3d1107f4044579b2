//! Names as rmw_zenoh builds them from a topic and its type (`TopicInfo` in `liveliness_utils.cpp`,
//! `_create_type_name` in `type_support_common.cpp`).
//!
//! Our key `<robot>/<part>/<topic>` is the ROS 2 topic `/<robot>/<part>/<topic>` (the robot is the
//! namespace), and travels on `<domain>/<robot>/<part>/<topic>/<pkg>::msg::dds_::<Type>_/RIHS01_<sha256>`.

use crate::msg::type_hash::TypeHashError;

/// `pkg/msg/Name` -> `pkg::msg::dds_::Name_`, the DDS-style type name rmw_zenoh puts in keys and tokens.
pub fn dds_type_name(type_name: &str) -> String {
    match type_name.rsplit_once('/') {
        Some((namespace, name)) => format!("{}::dds_::{name}_", namespace.replace('/', "::")),
        None => format!("dds_::{type_name}_"),
    }
}

/// The ROS 2 topic name of one of our keys: `/` in front.
pub fn topic_name(key: &str) -> String {
    format!("/{key}")
}

/// The data key expression of `key` carrying `type_name` in ROS 2 domain `domain`: the topic without its
/// leading slash, between the domain and the type's name and hash. `key` may hold `*` elements (a
/// subscription to every source of a command).
pub fn data_key(domain: u32, key: &str, type_name: &str) -> Result<String, TypeHashError> {
    let hash = crate::msg::ros2_type_hash(type_name)?;
    Ok(data_key_with_hash(domain, key, type_name, &hash))
}

/// [`data_key`] with the type's hash already known.
pub fn data_key_with_hash(domain: u32, key: &str, type_name: &str, hash: &str) -> String {
    format!(
        "{domain}/{}/{}/{hash}",
        key.trim_matches('/'),
        dds_type_name(type_name)
    )
}

/// Our key back from a data key expression: without the domain in front and the type and hash behind.
/// `None` for anything shorter.
pub fn key_of_data_key(data_key: &str) -> Option<&str> {
    let (_domain, rest) = data_key.split_once('/')?;
    let (rest, _hash) = rest.rsplit_once('/')?;
    let (key, _type) = rest.rsplit_once('/')?;
    (!key.is_empty()).then_some(key)
}

/// Whether `name` is a valid ROS 2 name element (a node name, a namespace or topic token): letters, digits
/// and `_`, not starting with a digit. Our key elements may also hold `-` and `.`, which ROS 2 refuses.
pub fn is_ros_name_element(name: &str) -> bool {
    let mut chars = name.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_are_dds_style() {
        assert_eq!(
            dds_type_name("sensor_msgs/msg/Image"),
            "sensor_msgs::msg::dds_::Image_"
        );
        assert_eq!(
            dds_type_name("tidybot_msgs/msg/ArmState"),
            "tidybot_msgs::msg::dds_::ArmState_"
        );
    }

    #[test]
    fn a_data_key_gives_its_key_back() {
        let key = data_key(7, "tidybot/arm/cmd/*", "tidybot_msgs/msg/ArmCommand").unwrap();
        assert!(key.starts_with("7/tidybot/arm/cmd/*/tidybot_msgs::msg::dds_::ArmCommand_/RIHS01_"));
        assert_eq!(key_of_data_key(&key), Some("tidybot/arm/cmd/*"));
        assert_eq!(key_of_data_key("0/a/b"), None);
        assert_eq!(key_of_data_key("nothing"), None);
    }

    #[test]
    fn ros_names_refuse_what_ros_2_refuses() {
        for ok in ["arm", "tidybot", "_x", "cam_2"] {
            assert!(is_ros_name_element(ok), "{ok}");
        }
        for bad in ["", "bot-2", "a.b", "2cam", "a/b"] {
            assert!(!is_ros_name_element(bad), "{bad}");
        }
    }
}
