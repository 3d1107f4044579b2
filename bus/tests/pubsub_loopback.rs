//! Typed pub/sub, counters and liveliness over real Zenoh sessions on loopback.

mod common;

use std::time::Duration;

use bus::msg::sensor_msgs::Image;
use bus::msg::tidybot_msgs::{BaseCommand, EStop};
use bus::{Delivery, ManualClock, Qos, Time};
use zenoh::Wait;

const WAIT: Duration = Duration::from_secs(10);

#[test]
fn typed_messages_arrive_stamped_and_sequenced() {
    let (a, b) = common::node_pair("sender", "receiver");
    let clock = ManualClock::starting_at(Time::from_secs_f64(100.0));
    let a = a.with_clock(std::sync::Arc::new(clock.clone()));
    let key = a.keys().base_cmd_from("sender").unwrap();
    let sub = b
        .subscriber::<BaseCommand>(&key, Delivery::Fifo(64))
        .unwrap();
    let _alive = b.declare_alive().unwrap();
    common::wait_until_alive(&a, "receiver");

    let publisher = a
        .publisher::<BaseCommand>(&key, Qos::COMMAND)
        .unwrap()
        .with_frame_id("odom");
    for i in 0..3 {
        let mut cmd = common::base_command();
        cmd.header = Default::default();
        cmd.target[0] = i as f64;
        assert_eq!(publisher.publish(&mut cmd).unwrap(), i);
        clock.advance(Duration::from_millis(100));
    }
    for i in 0..3u64 {
        let got = sub.recv_timeout(WAIT).expect("a command");
        assert_eq!(got.msg.target[0], i as f64);
        assert_eq!(got.msg.header.frame_id, "odom");
        assert_eq!(
            got.msg.header.stamp,
            Time::from_secs_f64(100.0 + 0.1 * i as f64)
        );
        let meta = got.meta.expect("stream metadata");
        assert_eq!(meta.seq, i);
        assert_eq!(got.key, "tidybot/base/cmd/sender");
    }
    let stats = sub.stats();
    assert_eq!((stats.received, stats.lost, stats.decode_errors), (3, 0, 0));
}

#[test]
fn publish_stamped_keeps_the_given_stamp() {
    let (a, b) = common::node_pair("policy", "executor");
    let key = a.keys().policy_chunk();
    let sub = b
        .subscriber::<bus::msg::tidybot_msgs::ActionChunk>(&key, Delivery::Latest(4))
        .unwrap();
    let _alive = b.declare_alive().unwrap();
    common::wait_until_alive(&a, "executor");
    let publisher = a.publisher(&key, Qos::STREAM).unwrap();
    let chunk = common::action_chunk();
    publisher.publish_stamped(&chunk).unwrap();
    let got = sub.recv_timeout(WAIT).unwrap();
    assert_eq!(got.msg, chunk);
}

#[test]
fn garbage_and_wrong_types_are_counted_and_the_stream_goes_on() {
    let (a, b) = common::node_pair("noisy", "camera-sink");
    let key = a.keys().camera_image(bus::Camera::Wrist);
    let sub = b.subscriber::<Image>(&key, Delivery::Fifo(16)).unwrap();
    let _alive = b.declare_alive().unwrap();
    common::wait_until_alive(&a, "camera-sink");

    // 1. raw bytes that are not CDR at all
    a.session()
        .put(key.clone(), vec![0xffu8; 7])
        .wait()
        .unwrap();
    // 2. a valid CDR message of another type, announced as such
    let wrong = a.publisher::<EStop>(&key, Qos::COMMAND).unwrap();
    wrong.publish(&mut common::estop()).unwrap();
    // 3. a good image
    let images = a.publisher::<Image>(&key, Qos::SENSOR).unwrap();
    images.publish(&mut common::image()).unwrap();

    let got = sub
        .recv_timeout(WAIT)
        .expect("the good image still arrives");
    assert_eq!(got.msg.data, common::image().data);
    let stats = sub.stats();
    assert_eq!(stats.decode_errors, 2, "{stats:?}");
    assert_eq!(stats.received, 1);
    assert!(sub.try_recv().is_none());
}

/// A foreign node `a` and a listener of the e-stop key, alive and seen by `a`: (a, its subscriber, the
/// listener's node and token, held for the test).
fn foreign_estop_listener() -> (
    bus::Node,
    bus::Subscriber<EStop>,
    (bus::Node, bus::liveliness::AliveToken),
) {
    let (a, b) = common::node_pair("foreign", "listener");
    let sub = b
        .subscriber::<EStop>(&a.keys().estop(), Delivery::Fifo(4))
        .unwrap();
    let alive = b.declare_alive().unwrap();
    common::wait_until_alive(&a, "listener");
    (a, sub, (b, alive))
}

#[test]
fn a_foreign_attachment_of_another_layout_is_counted_and_the_sample_still_decoded() {
    let (a, sub, _listener) = foreign_estop_listener();
    let key = a.keys().estop();
    let payload = bus::cdr::encode(&common::estop()).unwrap();
    // rmw_zenoh's layout is 33 bytes with the GID's length (16) at byte 16: a shorter one, and one whose
    // length byte lies.
    let mut lying = [0u8; 33];
    lying[16] = 200;
    for attachment in [vec![1u8, 2, 3], lying.to_vec()] {
        a.session()
            .put(key.clone(), payload.clone())
            .attachment(attachment)
            .wait()
            .unwrap();
        let got = sub.recv_timeout(WAIT).unwrap();
        assert!(got.meta.is_none());
        assert_eq!(got.msg, common::estop());
    }
    let stats = sub.stats();
    assert_eq!(
        (stats.bad_attachments, stats.unsequenced, stats.received),
        (2, 0, 2)
    );
}

#[test]
fn unsequenced_samples_from_foreign_publishers_are_decoded_and_counted() {
    let (a, sub, _listener) = foreign_estop_listener();
    let key = a.keys().estop();
    // What a plain ROS 2 tool would send: the CDR payload, no schema, no attachment.
    let payload = bus::cdr::encode(&common::estop()).unwrap();
    a.session().put(key.clone(), payload).wait().unwrap();
    let got = sub.recv_timeout(WAIT).unwrap();
    assert!(got.meta.is_none());
    assert_eq!(got.msg, common::estop());
    assert_eq!(sub.stats().unsequenced, 1);
}

#[test]
fn liveliness_reports_joins_and_deaths() {
    let (a, b) = common::node_pair("watcher", "commander");
    let watch = a.watch_alive().unwrap();
    let token = b.declare_alive().unwrap();
    assert!(watch.wait_for("commander", true, WAIT));
    assert_eq!(
        watch.next_event(WAIT),
        Some(bus::liveliness::AliveEvent {
            node: "commander".into(),
            alive: true
        })
    );
    drop(token);
    assert!(watch.wait_for("commander", false, WAIT), "token withdrawn");

    // A session that goes away takes its token with it (what a crash looks like from outside).
    let _again = b.declare_alive().unwrap();
    assert!(watch.wait_for("commander", true, WAIT));
    drop(_again);
    drop(b);
    assert!(watch.wait_for("commander", false, WAIT));
}

#[test]
fn node_names_obey_key_rules() {
    let err = bus::Node::open("bad/name", &bus::SessionConfig::default().insecure())
        .err()
        .expect("rejected");
    assert!(err.to_string().contains("bad/name"));
}

#[test]
fn clients_talk_through_a_router() {
    // The laptop <-> robot set-up: a hub in router mode, every process a client of it.
    let port = bus::session::free_loopback_port().unwrap();
    let router = bus::SessionConfig::router_on(port).insecure();
    let client = bus::SessionConfig::client_of(port).insecure();
    let _hub = bus::Node::open("hub", &router).unwrap();
    let laptop = bus::Node::open("laptop", &client).unwrap();
    let robot = bus::Node::open("robot", &client).unwrap();
    let key = robot.keys().estop();
    let sub = robot.subscriber::<EStop>(&key, Delivery::Fifo(4)).unwrap();
    let _alive = robot.declare_alive().unwrap();
    common::wait_until_alive(&laptop, "robot");
    laptop
        .publisher::<EStop>(&key, Qos::COMMAND)
        .unwrap()
        .publish(&mut common::estop())
        .unwrap();
    assert!(sub.recv_timeout(WAIT).unwrap().msg.engaged);
}

#[test]
fn a_client_started_before_its_router_waits_for_it_within_its_connect_timeout() {
    // A laptop's policy started while the robot's router (or the link to it) is still coming up.
    let port = bus::session::free_loopback_port().unwrap();
    let client = bus::SessionConfig::client_of(port).insecure();
    let opening = std::thread::spawn(move || bus::Node::open("laptop", &client));
    std::thread::sleep(Duration::from_millis(700));
    let _hub = bus::Node::open("hub", &bus::SessionConfig::router_on(port).insecure()).unwrap();
    let laptop = opening
        .join()
        .unwrap()
        .expect("the client connects once the router is up");
    let _alive = laptop.declare_alive().unwrap();
}

#[test]
fn a_client_whose_router_never_comes_gives_up_after_its_connect_timeout() {
    let port = bus::session::free_loopback_port().unwrap();
    let client = bus::SessionConfig {
        connect_timeout_ms: 500,
        ..bus::SessionConfig::client_of(port).insecure()
    };
    let started = std::time::Instant::now();
    let Err(err) = bus::Node::open("laptop", &client) else {
        panic!("a client without a router opened")
    };
    let waited = started.elapsed();
    assert!(
        waited >= Duration::from_millis(450),
        "gave up after {waited:?}: {err}"
    );
    assert!(waited < Duration::from_secs(5), "took {waited:?}");
}

#[test]
fn shipped_zenoh_config_files_load_and_never_scout() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/zenoh");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let cfg = bus::SessionConfig {
            config_file: Some(path.clone()),
            ..bus::SessionConfig::default().insecure()
        };
        let z = cfg
            .zenoh_config()
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(z.get_json("scouting/multicast/enabled").unwrap(), "false");
        n += 1;
    }
    assert!(n >= 2);
}
