//! Cross-process tests: separate OS processes of the `stack` binary talking over Zenoh on loopback.

use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use bus::session::{free_loopback_port, loopback_endpoint};

const STACK: &str = env!("CARGO_BIN_EXE_stack");

/// A child process that is killed if the test fails before it exits.
struct Proc(Child);

impl Proc {
    fn spawn(args: &[&str]) -> Self {
        let child = Command::new(STACK)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("stack starts");
        Proc(child)
    }

    /// Waits (bounded) for exit and parses the last stdout line as JSON.
    fn finish(mut self, limit: Duration) -> (bool, serde_json::Value) {
        let deadline = Instant::now() + limit;
        let status = loop {
            if let Some(status) = self.0.try_wait().unwrap() {
                break status;
            }
            assert!(
                Instant::now() < deadline,
                "process did not finish in {limit:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        let mut out = String::new();
        self.0
            .stdout
            .take()
            .unwrap()
            .read_to_string(&mut out)
            .unwrap();
        let last = out.lines().last().unwrap_or_default();
        let json = serde_json::from_str(last).unwrap_or_else(|e| panic!("{e}: {out}"));
        (status.success(), json)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn ten_thousand_sequenced_messages_cross_processes_without_loss() {
    let port = free_loopback_port().unwrap();
    let listen = loopback_endpoint(port);
    let count = "10000";
    let recv = Proc::spawn(&[
        "bus",
        "recv",
        "--listen",
        &listen,
        "--count",
        count,
        "--timeout-s",
        "60",
    ]);
    let send = Proc::spawn(&[
        "bus",
        "send",
        "--connect",
        &listen,
        "--count",
        count,
        "--wait-timeout-s",
        "60",
    ]);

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
    let node = bus::Node::open("watcher", &bus::SessionConfig::listening_on(port)).unwrap();
    let watch = node.watch_alive().unwrap();
    let mut echo = Proc::spawn(&[
        "bus",
        "echo",
        "--connect",
        &loopback_endpoint(port),
        "--follow",
        "nobody",
        "--max-seconds",
        "60",
    ]);
    assert!(watch.wait_for("bus-echo", true, Duration::from_secs(30)));
    echo.0.kill().unwrap(); // SIGKILL: no chance to say goodbye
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
    let recv = Proc::spawn(&[
        "bus",
        "recv",
        "--listen",
        &loopback_endpoint(port),
        "--count",
        "5",
        "--timeout-s",
        "0.5",
    ]);
    let (ok, r) = recv.finish(Duration::from_secs(30));
    assert!(!ok);
    assert_eq!(r["received"], 0);
}
