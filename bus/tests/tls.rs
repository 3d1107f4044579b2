//! Mutual TLS over real Zenoh sessions on loopback (`bus::pki`): a router with the robot's identity, a
//! client with an identity from the same CA talks to it; a client with no certificate, one from another
//! robot's CA, and one that speaks plain TCP to the TLS port cannot open a session at all.

use std::path::Path;
use std::time::{Duration, Instant};

use bus::msg::tidybot_msgs::EStop;
use bus::pki::{Pki, Role};
use bus::session::{free_loopback_port, Mode, SessionConfig};
use bus::{Delivery, Node, Qos};

fn router(port: u16, pki: &Path) -> Node {
    let config = SessionConfig {
        mode: Some(Mode::Router),
        pki: Some(pki.to_path_buf()),
        ..SessionConfig::listening_on(port)
    };
    Node::open("sim", &config).expect("the router opens with its identity")
}

fn client(port: u16, pki: Option<&Path>, identity: &str) -> Result<Node, bus::BusError> {
    let config = SessionConfig {
        pki: pki.map(Path::to_path_buf),
        ..SessionConfig::client_of(port)
    };
    Node::open(identity, &config)
}

#[test]
fn only_identities_of_the_robot_s_ca_can_open_a_session() {
    let tmp = tempfile::tempdir().unwrap();
    let robot_pki = Pki::init(&tmp.path().join("robot"), "tidybot").unwrap();
    robot_pki.issue("sim", Role::Driver).unwrap();
    robot_pki.issue("viewer", Role::Viewer).unwrap();
    let other_pki = Pki::init(&tmp.path().join("other"), "tidybot").unwrap();
    other_pki.issue("viewer", Role::Viewer).unwrap();

    let port = free_loopback_port().unwrap();
    let hub = router(port, robot_pki.dir());
    let key = hub.keys().estop();
    let good = client(port, Some(robot_pki.dir()), "viewer").expect("the robot's own identity");
    let received = good.subscriber::<EStop>(&key, Delivery::Fifo(8)).unwrap();
    let publisher = hub.publisher::<EStop>(&key, Qos::COMMAND).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let mut estop = EStop {
            engaged: true,
            ..Default::default()
        };
        publisher.publish(&mut estop).unwrap();
        if received.recv_timeout(Duration::from_millis(100)).is_some() {
            break;
        }
        assert!(Instant::now() < deadline, "nothing crossed the TLS link");
    }

    // The same name from another robot's CA, no certificate at all, and plain TCP: no session.
    assert!(client(port, Some(other_pki.dir()), "viewer").is_err());
    let no_certificate = SessionConfig {
        connect: vec![format!("tls/127.0.0.1:{port}")],
        ..SessionConfig::client_of(port).insecure()
    };
    assert!(Node::open("intruder", &no_certificate).is_err());
    assert!(
        Node::open("intruder", &SessionConfig::client_of(port).insecure()).is_err(),
        "plain TCP to the TLS port"
    );
}

#[test]
fn an_identity_that_was_never_issued_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let pki = Pki::init(&tmp.path().join("pki"), "tidybot").unwrap();
    let err = client(free_loopback_port().unwrap(), Some(pki.dir()), "nobody")
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("stack pki issue nobody"), "{err}");
}

/// Publishes on `key` as `from` until `to` receives it (true), or for `patience` (false).
fn reaches<M: bus::Message + Default + Clone>(
    from: &Node,
    to: &Node,
    key: &str,
    patience: Duration,
) -> bool {
    let received = to.subscriber::<M>(key, Delivery::Fifo(64)).unwrap();
    let publisher = from.publisher::<M>(key, Qos::COMMAND).unwrap();
    let deadline = Instant::now() + patience;
    while Instant::now() < deadline {
        publisher.publish(&mut M::default()).unwrap();
        if received.recv_timeout(Duration::from_millis(50)).is_some() {
            return true;
        }
    }
    false
}

#[test]
fn the_router_lets_each_identity_do_what_its_role_may_and_nothing_else() {
    use bus::msg::tidybot_msgs::{ArmCommand, EpisodeEvent, Status};
    let tmp = tempfile::tempdir().unwrap();
    let pki = Pki::init(&tmp.path().join("robot"), "tidybot").unwrap();
    for (name, role) in [
        ("sim", Role::Driver),
        ("arm", Role::Daemon),
        ("executor", Role::Controller),
        ("eval", Role::Operator),
        ("viewer", Role::Viewer),
    ] {
        pki.issue(name, role).unwrap();
    }
    let port = free_loopback_port().unwrap();
    let hub = router(port, pki.dir());
    let node = |name: &str| client(port, Some(pki.dir()), name).unwrap();
    let (arm, executor, eval, viewer) =
        (node("arm"), node("executor"), node("eval"), node("viewer"));
    let keys = arm.keys().clone();
    let router_status = eval
        .subscriber::<Status>(&keys.status("sim").unwrap(), Delivery::Fifo(256))
        .unwrap();
    let patience = Duration::from_secs(5);
    let refused = Duration::from_millis(1500);

    // Arm commands: the controller's arrive on the keys of whom it speaks for (the executor: the
    // policy's), on nobody else's; the viewer's never do.
    let from = |source: &str| keys.arm_cmd_from(source).unwrap();
    assert!(reaches::<ArmCommand>(
        &executor,
        &arm,
        &from("policy"),
        patience
    ));
    assert!(!reaches::<ArmCommand>(
        &executor,
        &arm,
        &from("teleop"),
        refused
    ));
    assert!(!reaches::<ArmCommand>(
        &viewer,
        &arm,
        &from("viewer"),
        refused
    ));
    // Episode events (who is in charge): the operator's only.
    assert!(reaches::<EpisodeEvent>(
        &eval,
        &arm,
        &keys.episode_event(),
        patience
    ));
    assert!(!reaches::<EpisodeEvent>(
        &viewer,
        &arm,
        &keys.episode_event(),
        refused
    ));
    assert!(!reaches::<EpisodeEvent>(
        &executor,
        &arm,
        &keys.episode_event(),
        refused
    ));
    // Hardware commands: the daemons' only, never a controller's straight to the motors.
    let hw = keys.hw("arm", "cmd").unwrap();
    assert!(!reaches::<ArmCommand>(&executor, &viewer, &hw, refused));
    // Anyone may engage the e-stop; only the operator may reset it.
    assert!(reaches::<EStop>(&viewer, &arm, &keys.estop(), patience));
    assert!(reaches::<EStop>(&eval, &arm, &keys.estop_reset(), patience));
    assert!(!reaches::<EStop>(
        &viewer,
        &arm,
        &keys.estop_reset(),
        refused
    ));
    assert!(!reaches::<EStop>(
        &executor,
        &arm,
        &keys.estop_reset(),
        refused
    ));
    // Each identity reports its own status, and no one else's.
    let own = keys.status("viewer").unwrap();
    assert!(reaches::<Status>(&viewer, &eval, &own, patience));
    let other = keys.status("arm").unwrap();
    assert!(!reaches::<Status>(&viewer, &eval, &other, refused));

    // The router counted every refusal by the identity that sent it, and said so on its status.
    let counted = bus::refusals::read(hub.session()).unwrap();
    for who in ["viewer", "executor"] {
        assert!(counted.of(who) > 0, "{who}: {}", counted.summary());
    }
    assert_eq!(counted.of("eval"), 0, "{}", counted.summary());
    assert_eq!(counted.of("arm"), 0, "{}", counted.summary());
    let deadline = Instant::now() + Duration::from_secs(5);
    let count_of = |s: &Status| s.values[0].value.parse::<u64>().unwrap();
    let reported = loop {
        let newest = router_status
            .drain()
            .into_iter()
            .rfind(|r| r.msg.code == bus::refusals::CODE);
        if let Some(r) = newest.filter(|r| count_of(&r.msg) >= counted.total()) {
            break r.msg;
        }
        assert!(
            Instant::now() < deadline,
            "the router never reported its refusals"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(reported.node, "sim");
    assert_eq!(reported.values[0].key, "count");
    for who in ["viewer", "executor"] {
        assert!(reported.message.contains(who), "{}", reported.message);
    }
}
