//! The robot's cameras from `camera run` instead of the simulator's (`sim serve --camera-hz 0`): the policy
//! server pairs the two drivers' frames with the daemons' states and sends chunks computed from them.

mod common;

use std::time::{Duration, Instant};

use bus::msg::sensor_msgs::Image;
use bus::msg::tidybot_msgs::{ActionChunk, EpisodeEvent, Status};
use bus::msg::Header;
use bus::session::loopback_endpoint;
use bus::{Camera, Delivery, Qos, Time};
use common::{binary, Proc};

#[test]
fn the_policy_server_acts_on_the_frames_of_camera_run() {
    let port = bus::session::free_loopback_port().unwrap();
    let hub = loopback_endpoint(port);
    let _sim = common::sim_router(&hub, &["--camera-hz", "0", "--max-wall-s", "90"]);
    let operator = common::client_when_up("operator", port, Duration::from_secs(30));
    let client = ["--mode", "client", "--connect", hub.as_str()];
    let mut processes = Vec::new();
    for daemon in ["base", "arm"] {
        processes.push(Proc::spawn(
            &binary(daemon),
            &[&["run"][..], &client].concat(),
        ));
    }
    for (camera, pattern) in [("base", "ball"), ("wrist", "smpte")] {
        let source = format!("videotestsrc is-live=true pattern={pattern}");
        let args = [
            &["run", "--camera", camera, "--source", &source][..],
            &client,
        ]
        .concat();
        processes.push(Proc::spawn(&binary("camera"), &args));
    }
    let ckpt = concat!(env!("CARGO_MANIFEST_DIR"), "/checkpoints/lite-cp-lift-cube");
    let serve = [&["serve", "--ckpt", ckpt, "--sampler", "cp1"][..], &client].concat();
    processes.push(Proc::spawn(&binary("policy"), &serve));
    let watch = operator.watch_alive().unwrap();
    for node in [
        "sim",
        "base",
        "arm",
        "camera_base",
        "camera_wrist",
        "policy",
    ] {
        assert!(
            watch.wait_for(node, true, Duration::from_secs(60)),
            "{node} never came up"
        );
    }
    let keys = operator.keys().clone();
    let wrist = operator
        .subscriber::<Image>(&keys.camera_image(Camera::Wrist), Delivery::Fifo(1024))
        .unwrap();
    let base = operator
        .subscriber::<Image>(&keys.camera_image(Camera::Base), Delivery::Fifo(1024))
        .unwrap();
    let chunks = operator
        .subscriber::<ActionChunk>(&keys.policy_chunk(), Delivery::Fifo(64))
        .unwrap();
    let status = operator
        .subscriber::<Status>(&keys.status("policy").unwrap(), Delivery::Fifo(256))
        .unwrap();
    let events = operator
        .publisher::<EpisodeEvent>(&keys.episode_event(), Qos::COMMAND)
        .unwrap();
    let _alive = operator.declare_alive().unwrap();
    // Hand control to the policy until a chunk comes.
    let start = Instant::now();
    let chunk = loop {
        let mut event = EpisodeEvent {
            header: Header::new(Time::default(), ""),
            kind: EpisodeEvent::START,
            task: "lift_cube".into(),
            controller: "policy".into(),
            ..Default::default()
        };
        events.publish(&mut event).unwrap();
        if let Some(c) = chunks.recv_timeout(Duration::from_secs(2)) {
            break c.msg;
        }
        if start.elapsed() > Duration::from_secs(30) {
            let said: Vec<String> = status
                .drain()
                .into_iter()
                .map(|s| format!("{}: {}", s.msg.code, s.msg.message))
                .collect();
            panic!("no chunk from the policy server; it said {said:?}");
        }
    };
    assert!(chunk.actions.iter().all(|a| a.is_finite()));
    // Its stamp is that of the newest observation it used: a frame of one of the two drivers (the simulator
    // renders none).
    let stamps: Vec<Time> = wrist
        .drain()
        .into_iter()
        .chain(base.drain())
        .map(|r| r.msg.header.stamp)
        .collect();
    assert!(!stamps.is_empty(), "the camera drivers published frames");
    assert!(
        stamps.contains(&chunk.header.stamp),
        "the chunk at {:?} comes from none of the drivers' frames",
        chunk.header.stamp
    );
}
