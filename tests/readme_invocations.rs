//! Every long-running binary as the README starts it (the README's flags, a free loopback port in place of
//! 7447, a scratch directory for outputs), side by side on one bus for a few seconds: none may exit, panic
//! or stop on a command-line error. A flag declared twice (as `teleop web --listen` once was) panics at
//! start-up in clap, which only running the binary finds.

mod common;

use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// A child whose stderr is kept, killed when dropped.
struct Running {
    what: String,
    child: Child,
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start(binary: &str, args: &[&str]) -> Running {
    let child = Command::new(common::binary(binary))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{binary} starts: {e}"));
    Running {
        what: format!("{binary} {}", args.join(" ")),
        child,
    }
}

#[test]
fn every_long_running_binary_starts_as_the_readme_says() {
    let port = bus::session::free_loopback_port().unwrap();
    let hub = format!("tcp/127.0.0.1:{port}");
    let http = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let http_address = http.local_addr().unwrap().to_string();
    drop(http);
    let tmp = tempfile::tempdir().unwrap();
    let dataset = tmp.path().join("data/phone");
    let recordings = tmp.path().join("recordings");
    let ckpt = concat!(env!("CARGO_MANIFEST_DIR"), "/checkpoints/lite-cp-lift-cube");
    let (dataset, recordings) = (dataset.display(), recordings.display());
    let client = format!("--mode client --connect {hub}");
    // The README's lines (the router first: the clients retry it for a while, but give it a moment).
    let readme = [
        ("sim", format!("serve --mode router --listen {hub}")),
        ("base", format!("run {client} --controller teleop")),
        ("arm", format!("run {client} --controller teleop")),
        (
            "teleop",
            format!("web {client} --task lift_cube --http {http_address}"),
        ),
        (
            "replay",
            format!("record {client} --dataset {dataset} --rrd-dir {recordings}"),
        ),
        (
            "policy",
            format!("serve --ckpt {ckpt} --sampler cp1 {client}"),
        ),
        ("executor", format!("run --n-action-steps 14 {client}")),
    ];
    let mut running = Vec::new();
    for (binary, args) in &readme {
        running.push(start(binary, &args.split_whitespace().collect::<Vec<_>>()));
        if running.len() == 1 {
            std::thread::sleep(Duration::from_millis(500));
        }
    }
    std::thread::sleep(Duration::from_secs(4));
    let mut problems = Vec::new();
    for r in &mut running {
        if let Some(status) = r.child.try_wait().unwrap() {
            let mut stderr = String::new();
            let _ = r.child.stderr.take().unwrap().read_to_string(&mut stderr);
            problems.push(format!("`{}` exited ({status}):\n{stderr}", r.what));
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n\n"));
}
