//! Every message type of the wire contract, decoded from untrusted bytes as a subscriber does (CDR, then the
//! type's own invariants), and the stream attachment (rmw_zenoh's 33 bytes). Whatever decodes must encode,
//! and encode to bytes that decode to the same bytes again: a receiver can forward what it accepted.
#![no_main]

use bus::msg::geometry_msgs::PoseStamped;
use bus::msg::sensor_msgs::{Image, JointState};
use bus::msg::tidybot_msgs::{
    ActionChunk, ArmCommand, ArmState, BaseCommand, BaseState, EStop, EpisodeEvent, SimAck,
    SimEpisode, SimReset, SimTick, Status,
};
use bus::msg::Message;
use bus::pubsub::meta::StreamMeta;

fn round_trip<M: Message>(payload: &[u8]) {
    let Ok(message) = bus::cdr::decode::<M>(payload) else {
        return;
    };
    let bytes = bus::cdr::encode(&message).expect("a decoded message encodes");
    let again = bus::cdr::decode::<M>(&bytes).expect("what we encode decodes");
    let bytes_again = bus::cdr::encode(&again).expect("a decoded message encodes");
    assert_eq!(bytes, bytes_again, "{} does not round-trip", M::TYPE_NAME);
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    // The first byte picks the type, the rest is the payload.
    let Some((&which, payload)) = data.split_first() else {
        return;
    };
    match which % 15 {
        // The order of `for_each_example!` in bus/tests/common, which writes the seed corpus.
        0 => round_trip::<Image>(payload),
        1 => round_trip::<JointState>(payload),
        2 => round_trip::<PoseStamped>(payload),
        3 => round_trip::<BaseState>(payload),
        4 => round_trip::<BaseCommand>(payload),
        5 => round_trip::<ArmState>(payload),
        6 => round_trip::<ArmCommand>(payload),
        7 => round_trip::<ActionChunk>(payload),
        8 => round_trip::<EpisodeEvent>(payload),
        9 => round_trip::<EStop>(payload),
        10 => round_trip::<Status>(payload),
        11 => round_trip::<SimReset>(payload),
        12 => round_trip::<SimEpisode>(payload),
        13 => round_trip::<SimTick>(payload),
        _ => {
            round_trip::<SimAck>(payload);
            if let Some(meta) = StreamMeta::from_bytes(payload) {
                assert_eq!(StreamMeta::from_bytes(&meta.to_bytes()), Some(meta));
            }
        }
    }
});
