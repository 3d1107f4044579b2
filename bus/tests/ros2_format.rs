//! rmw_zenoh's wire format as we write it, against the examples of rmw_zenoh's own design document
//! (ros2/rmw_zenoh, rolling: "Graph Cache" and "Topic and Service name mapping to Zenoh key expressions",
//! from the demo_nodes_cpp talker and listener) and the type hashes ROS 2 generates.

use bus::ros2::graph::{EntityKind, NodeInfo, QosProfile};
use bus::ros2::names::{data_key, dds_type_name};

/// std_msgs/msg/String's RIHS01 hash, as design.md's examples carry it.
const STRING_HASH: &str = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";

fn node(zid: &str, name: &str) -> NodeInfo {
    // rcl hands rmw_zenoh "/" for the default enclave and namespace.
    NodeInfo {
        domain: 2,
        zid: zid.to_string(),
        node_id: 0,
        enclave: "/".to_string(),
        namespace: "/".to_string(),
        name: name.to_string(),
    }
}

fn keep_last(depth: usize) -> QosProfile {
    QosProfile {
        depth,
        ..QosProfile::DEFAULT
    }
}

#[test]
fn our_type_hash_of_std_msgs_string_is_the_one_in_rmw_zenoh_s_examples() {
    let hash = bus::msg::type_hash::type_hash("std_msgs/msg/String", |name| {
        (name == "std_msgs/msg/String").then_some("string data\n")
    })
    .unwrap();
    assert_eq!(hash, STRING_HASH);
}

#[test]
fn graph_tokens_equal_rmw_zenoh_s_for_the_demo_talker_and_listener() {
    let listener = node("aac3178e146ba6f1fc6e6a4085e77f21", "listener");
    assert_eq!(
        listener.node_token(),
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    );
    let string = dds_type_name("std_msgs/msg/String");
    assert_eq!(
        listener.topic_token(
            10,
            EntityKind::Subscription,
            "/chatter",
            &string,
            STRING_HASH,
            &keep_last(10)
        ),
        format!(
            "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/\
             std_msgs::msg::dds_::String_/{STRING_HASH}/::,10:,:,:,,"
        )
    );
    let talker = node("8b20917502ee955ac4476e0266340d5c", "talker");
    assert_eq!(
        talker.topic_token(
            10,
            EntityKind::Publisher,
            "/chatter",
            &string,
            STRING_HASH,
            &keep_last(7)
        ),
        format!(
            "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/\
             std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,"
        )
    );
}

#[test]
fn data_keys_carry_the_domain_the_topic_and_the_type_ros_2_hashes() {
    // design.md: `0/chatter/std_msgs::msg::dds_::String_/RIHS01_...`, the topic without its leading slash;
    // the Image hash is the one ROS 2 generates (bus/tests/cdr_codec.rs cites where from).
    assert_eq!(
        data_key(0, "tidybot/camera/wrist/image", "sensor_msgs/msg/Image").unwrap(),
        "0/tidybot/camera/wrist/image/sensor_msgs::msg::dds_::Image_/\
         RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47"
    );
}
