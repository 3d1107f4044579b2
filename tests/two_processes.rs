//! Cross-process tests: separate OS processes of the `bus` binary talking over Zenoh on loopback.

mod common;

use std::time::{Duration, Instant};

use bus::session::{free_loopback_port, loopback_endpoint};
use common::Proc;

#[test]
fn ten_thousand_sequenced_messages_cross_processes_without_loss() {
    let port = free_loopback_port().unwrap();
    let listen = loopback_endpoint(port);
    let count = "10000";
    let recv = Proc::spawn(
        &common::binary("bus"),
        &[
            "recv",
            "--listen",
            &listen,
            "--count",
            count,
            "--timeout-s",
            "60",
        ],
    );
    let send = Proc::spawn(
        &common::binary("bus"),
        &[
            "send",
            "--connect",
            &listen,
            "--count",
            count,
            "--wait-timeout-s",
            "60",
        ],
    );

    let (recv_ok, r) = recv.finish(Duration::from_secs(120));
    let (send_ok, s) = send.finish(Duration::from_secs(120));
    assert!(recv_ok && send_ok, "recv {r}\nsend {s}");
    assert_eq!(s["sent"], 10_000);
    assert_eq!(r["received"], 10_000, "{r}");
    assert_eq!(r["first_seq"], 0, "{r}");
    assert_eq!(r["last_seq"], 9_999, "{r}");
    assert_eq!(r["content_mismatches"], 0, "{r}");
    let stats = &r["stats"];
    for zero in [
        "lost",
        "decode_errors",
        "reordered",
        "unsequenced",
        "dropped",
    ] {
        assert_eq!(stats[zero], 0, "{zero}: {r}");
    }
    assert_eq!(stats["received"], 10_000);
}

#[test]
fn a_killed_process_disappears_from_liveliness() {
    // The mechanism a daemon uses to notice that whoever commands it has died.
    let port = free_loopback_port().unwrap();
    let node = bus::Node::open(
        "viewer",
        &common::session(bus::SessionConfig::listening_on(port)),
    )
    .unwrap();
    let watch = node.watch_alive().unwrap();
    let mut echo = Proc::spawn(
        &common::binary("bus"),
        &[
            "echo",
            "--connect",
            &loopback_endpoint(port),
            "--follow",
            "nobody",
            "--max-seconds",
            "60",
        ],
    );
    assert!(watch.wait_for("bus-echo", true, Duration::from_secs(30)));
    echo.child().kill().unwrap(); // SIGKILL: no chance to say goodbye
    let t = Instant::now();
    assert!(
        watch.wait_for("bus-echo", false, Duration::from_secs(10)),
        "death not noticed"
    );
    assert!(t.elapsed() < Duration::from_secs(10));
}

#[test]
fn a_receiver_without_a_sender_gives_up_with_an_error() {
    let port = free_loopback_port().unwrap();
    let recv = Proc::spawn(
        &common::binary("bus"),
        &[
            "recv",
            "--listen",
            &loopback_endpoint(port),
            "--count",
            "5",
            "--timeout-s",
            "0.5",
        ],
    );
    let (ok, r) = recv.finish(Duration::from_secs(30));
    assert!(!ok);
    assert_eq!(r["received"], 0);
}
