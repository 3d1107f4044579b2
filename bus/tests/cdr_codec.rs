//! CDR encoding: round trips of every message type, exact bytes against the CDR rules, and robustness of the
//! decoder against arbitrary and truncated input (property tests).

mod common;

use bus::cdr::{self, DecodeError, CDR_LE_HEADER};
use bus::msg::geometry_msgs::PoseStamped;
use bus::msg::sensor_msgs::{Image, JointState};
use bus::msg::tidybot_msgs::*;
use bus::msg::{Header, Message};
use bus::Time;
use proptest::prelude::*;

#[test]
fn every_message_type_round_trips() {
    macro_rules! round_trip {
        ($ty:ty, $value:expr) => {{
            let value: $ty = $value;
            let bytes = cdr::encode(&value).unwrap();
            assert_eq!(&bytes[..4], &CDR_LE_HEADER, "{}", <$ty>::TYPE_NAME);
            let back: $ty = cdr::decode(&bytes).unwrap();
            assert_eq!(back, value, "{}", <$ty>::TYPE_NAME);
        }};
    }
    for_each_example!(round_trip);
}

#[test]
fn every_type_name_has_a_msg_file() {
    let dir = bus::msg::msg_dir();
    for name in bus::msg::ALL_TYPES {
        let path = dir.join(bus::msg::msg_file(name));
        assert!(path.is_file(), "{} is missing", path.display());
    }
    macro_rules! listed {
        ($ty:ty, $value:expr) => {
            assert!(bus::msg::ALL_TYPES.contains(&<$ty>::TYPE_NAME));
        };
    }
    for_each_example!(listed);
}

#[test]
fn header_bytes_follow_the_cdr_rules() {
    // Encapsulation 00 01 00 00, int32 sec, uint32 nanosec, string = uint32 length (with NUL) + bytes + NUL.
    let h = PoseStamped {
        header: Header::new(Time { sec: 1, nanosec: 2 }, "ab"),
        pose: Default::default(),
    };
    let bytes = cdr::encode(&h).unwrap();
    let mut expected = vec![
        0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0, 0, b'a', b'b', 0,
    ];
    // geometry_msgs/Pose: 7 float64, the first aligned to 8 bytes counted from the end of the encapsulation
    // (body offset 15 -> 16: one padding byte).
    expected.push(0);
    for v in [0.0f64, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] {
        expected.extend_from_slice(&v.to_le_bytes());
    }
    assert_eq!(bytes, expected);
}

#[test]
fn big_endian_payloads_decode_too() {
    // BaseCommand written by hand in CDR_BE: header {sec 3, nanosec 4, frame ""}, mode 1, source "x",
    // target (1, 2, 3).
    let mut be = vec![0, 0, 0, 0];
    be.extend_from_slice(&3i32.to_be_bytes());
    be.extend_from_slice(&4u32.to_be_bytes());
    be.extend_from_slice(&1u32.to_be_bytes());
    be.push(0); // "" with its NUL; offset 13
    be.push(1); // mode; offset 14
    be.extend_from_slice(&[0, 0]); // align to 4 for the string length; offset 16
    be.extend_from_slice(&2u32.to_be_bytes());
    be.extend_from_slice(b"x\0"); // offset 22
    be.extend_from_slice(&[0, 0]); // align to 8; offset 24
    for v in [1.0f64, 2.0, 3.0] {
        be.extend_from_slice(&v.to_be_bytes());
    }
    let cmd: BaseCommand = cdr::decode(&be).unwrap();
    assert_eq!(cmd.header.stamp, Time { sec: 3, nanosec: 4 });
    assert_eq!(cmd.mode, 1);
    assert_eq!(cmd.source, "x");
    assert_eq!(cmd.target, [1.0, 2.0, 3.0]);
}

#[test]
fn malformed_payloads_are_typed_errors() {
    assert_eq!(cdr::decode::<EStop>(&[0, 1]), Err(DecodeError::TooShort(2)));
    assert!(matches!(
        cdr::decode::<EStop>(&[0, 7, 0, 0, 1, 2, 3, 4]),
        Err(DecodeError::UnsupportedEncapsulation([0, 7]))
    ));
    let mut estop = cdr::encode(&common::estop()).unwrap();
    estop.extend_from_slice(&[9, 9, 9, 9, 9]);
    assert!(matches!(
        cdr::decode::<EStop>(&estop),
        Err(DecodeError::TrailingBytes { extra: 5, .. })
    ));
    // A bool that is neither 0 nor 1.
    let mut bad_bool = cdr::encode(&common::estop()).unwrap();
    let bool_at = 4 + 4 + 4 + 4 + 1; // encapsulation, sec, nanosec, frame length, "" + NUL
    assert_eq!(bad_bool[bool_at], 1);
    bad_bool[bool_at] = 2;
    assert!(matches!(
        cdr::decode::<EStop>(&bad_bool),
        Err(DecodeError::Malformed { .. })
    ));
}

#[test]
fn zero_padding_after_the_message_is_accepted() {
    // Some writers round the payload up to a multiple of 4 with zeros.
    let mut bytes = cdr::encode(&common::estop()).unwrap();
    bytes.extend_from_slice(&[0, 0, 0]);
    assert_eq!(cdr::decode::<EStop>(&bytes).unwrap(), common::estop());
}

#[test]
fn structurally_impossible_messages_are_rejected() {
    let mut img = common::image();
    img.height += 1; // data now one row short
    let err = cdr::decode::<Image>(&cdr::encode(&img).unwrap()).unwrap_err();
    assert!(matches!(err, DecodeError::Invalid { .. }), "{err}");

    let mut chunk = common::action_chunk();
    chunk.actions.pop();
    let err = cdr::decode::<ActionChunk>(&cdr::encode(&chunk).unwrap()).unwrap_err();
    assert!(err.to_string().contains("207 action values"), "{err}");

    let mut js = common::joint_state();
    js.velocity.pop();
    assert!(cdr::decode::<JointState>(&cdr::encode(&js).unwrap()).is_err());
}

#[test]
fn a_length_prefix_far_beyond_the_payload_is_an_error_not_an_allocation() {
    let mut bytes = cdr::encode(&common::image()).unwrap();
    // data length field sits just before the pixel bytes
    let len_at = bytes.len() - 84 * 84 * 3 - 4;
    bytes[len_at..len_at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(cdr::decode::<Image>(&bytes).is_err());
}

/// Decodes `bytes` as every message type; the property is simply that nothing panics.
fn decode_as_every_type(bytes: &[u8]) {
    macro_rules! try_decode {
        ($ty:ty, $value:expr) => {
            let _ = cdr::decode::<$ty>(bytes);
        };
    }
    for_each_example!(try_decode);
}

fn encoded_examples() -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    macro_rules! push {
        ($ty:ty, $value:expr) => {
            out.push(cdr::encode::<$ty>(&$value).unwrap());
        };
    }
    for_each_example!(push);
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_bytes_never_panic(body in proptest::collection::vec(any::<u8>(), 0..512)) {
        decode_as_every_type(&body);
        // and the same bytes behind a valid encapsulation header, where the decoder goes deeper
        let mut framed = CDR_LE_HEADER.to_vec();
        framed.extend_from_slice(&body);
        decode_as_every_type(&framed);
    }

    #[test]
    fn truncated_payloads_are_errors(which in 0usize..11, cut in any::<prop::sample::Index>()) {
        let examples = encoded_examples();
        let full = &examples[which];
        let len = cut.index(full.len()); // strictly shorter than the full payload
        macro_rules! must_fail {
            ($ty:ty, $value:expr) => {
                if cdr::encode::<$ty>(&$value).unwrap() == *full {
                    prop_assert!(cdr::decode::<$ty>(&full[..len]).is_err(), "{} cut at {len}", <$ty>::TYPE_NAME);
                }
            };
        }
        for_each_example!(must_fail);
    }

    #[test]
    fn flipped_bytes_never_panic(which in 0usize..11, at in any::<prop::sample::Index>(), value in any::<u8>()) {
        let mut bytes = encoded_examples()[which].clone();
        let i = at.index(bytes.len());
        bytes[i] = value;
        decode_as_every_type(&bytes);
    }

    #[test]
    fn arbitrary_joint_states_round_trip(
        names in proptest::collection::vec("[a-z_0-9]{0,12}", 0..10),
        sec in any::<i32>(), nanosec in 0u32..1_000_000_000,
        frame in "\\PC{0,20}",
    ) {
        let n = names.len();
        let js = JointState {
            header: Header::new(Time { sec, nanosec }, frame),
            position: (0..n).map(|i| i as f64 * 0.5).collect(),
            velocity: vec![],
            effort: (0..n).map(|i| -(i as f64)).collect(),
            name: names,
        };
        let back: JointState = cdr::decode(&cdr::encode(&js).unwrap()).unwrap();
        prop_assert_eq!(back, js);
    }

    #[test]
    fn arbitrary_chunks_round_trip(
        horizon in 0u32..20, dim in 0u32..16, latency in 0.0f64..1.0, model in "\\PC{0,30}",
    ) {
        let chunk = ActionChunk {
            header: common::header("odom"),
            n_obs_steps: 2,
            dt: 0.1,
            horizon,
            action_dim: dim,
            actions: (0..horizon * dim).map(|i| (i as f32).sin()).collect(),
            inference_latency_s: latency,
            model_id: model,
        };
        let back: ActionChunk = cdr::decode(&cdr::encode(&chunk).unwrap()).unwrap();
        prop_assert_eq!(back, chunk);
    }
}

#[test]
fn type_hashes_of_standard_types_equal_those_ros_2_generates() {
    // RIHS01 values as ROS 2's rosidl_generator_c writes them into each type's generated
    // `<type>__description.c` (`<type>__get_type_hash` and the `*__EXPECTED_HASH` tables of the types that
    // reference it), e.g. std_msgs' `header__description.c` in the micro-ROS Kilted headers of
    // hpm_sdk (middleware/microros/kilted/include/std_msgs/std_msgs/msg/detail/) and the geometry_msgs
    // tables of ariac_msgs' generated `assembly_task__description.c`. The same values ship in every ROS 2
    // install's `share/<pkg>/msg/<Type>.json` (`type_hashes`).
    let expected = [
        (
            "builtin_interfaces/msg/Time",
            "b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
        ),
        (
            "std_msgs/msg/Header",
            "f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
        ),
        (
            "geometry_msgs/msg/Point",
            "6963084842a9b04494d6b2941d11444708d892da2f4b09843b9c43f42a7f6881",
        ),
        (
            "geometry_msgs/msg/Quaternion",
            "8a765f66778c8ff7c8ab94afcc590a2ed5325a1d9a076ffff38fbce36f458684",
        ),
        (
            "geometry_msgs/msg/Pose",
            "d501954e9476cea2996984e812054b68026ae0bfae789d9a10b23daf35cc90fa",
        ),
        (
            "geometry_msgs/msg/PoseStamped",
            "10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
        ),
        (
            "sensor_msgs/msg/Image",
            "d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
        ),
        (
            "sensor_msgs/msg/JointState",
            "a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
        ),
        // The `*__EXPECTED_HASH` tables of moveit_msgs' generated `grasp__description.c` (a Grasp holds
        // two JointTrajectory postures).
        (
            "builtin_interfaces/msg/Duration",
            "e8d009f659816f758b75334ee1a9ca5b5c0b859843261f14c7f937349599d93b",
        ),
        (
            "trajectory_msgs/msg/JointTrajectoryPoint",
            "de8907036d8bd45aac6f30cc9044a3d4a329c42cbf719aff7d95a584cfa532d7",
        ),
        (
            "trajectory_msgs/msg/JointTrajectory",
            "179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e",
        ),
    ];
    for (name, hash) in expected {
        assert_eq!(
            bus::msg::ros2_type_hash(name).unwrap(),
            format!("RIHS01_{hash}"),
            "{name}"
        );
    }
    // Every one of our own types hashes too (their definitions parse), each to its own value.
    let ours: std::collections::BTreeSet<String> = bus::msg::ALL_TYPES
        .iter()
        .map(|name| bus::msg::ros2_type_hash(name).unwrap())
        .collect();
    assert_eq!(ours.len(), bus::msg::ALL_TYPES.len());
}

#[test]
fn the_fuzz_seed_corpus_holds_every_message_type_as_it_encodes_today() {
    // fuzz/corpus/cdr_messages/: one file per type, its selector byte (the type's place in
    // `for_each_example!`, as fuzz/fuzz_targets/cdr_messages.rs matches it) then the example's CDR bytes.
    // FUZZ_SEEDS_WRITE=1 rewrites them after a change to the messages.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/cdr_messages");
    let write = std::env::var_os("FUZZ_SEEDS_WRITE").is_some();
    let mut index = 0u8;
    macro_rules! seed {
        ($ty:ty, $value:expr) => {{
            let value: $ty = $value;
            let mut bytes = vec![index];
            bytes.extend(cdr::encode(&value).unwrap());
            let name = <$ty>::TYPE_NAME.rsplit('/').next().unwrap();
            let path = dir.join(format!("{index:02}-{name}"));
            if write {
                std::fs::create_dir_all(&dir).unwrap();
                std::fs::write(&path, &bytes).unwrap();
            }
            let committed = std::fs::read(&path).unwrap_or_else(|e| {
                panic!("{}: {e} (FUZZ_SEEDS_WRITE=1 writes it)", path.display())
            });
            assert_eq!(
                committed,
                bytes,
                "{} is stale: FUZZ_SEEDS_WRITE=1 rewrites it",
                path.display()
            );
            index += 1;
        }};
    }
    for_each_example!(seed);
    assert_eq!(
        index, 15,
        "fuzz/fuzz_targets/cdr_messages.rs picks among 15 types"
    );
}
