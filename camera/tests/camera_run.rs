//! `camera run` as the README starts it, against GStreamer's test pattern and against a real RTSP server
//! (gst-rtsp-server from Debian, `tests/rtsp_server.py`): frames at the policy's size and rate, stamps
//! moving forward with the wall clock, and an RTSP server killed mid-stream reported within a second and
//! recovered from when it is back.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use bus::msg::sensor_msgs::Image;
use bus::msg::tidybot_msgs::Status;
use bus::pki::Role;
use bus::{Clock, Delivery, Node, Received, SessionConfig, Time, WallClock};

/// A child process killed when dropped.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

struct Bus {
    pki: bus::scratch_pki::ScratchPki,
    port: u16,
    observer: Node,
}

fn bus() -> Bus {
    let pki = bus::scratch_pki::ScratchPki::new(&[("observer", Role::Viewer)]).unwrap();
    let port = bus::session::free_loopback_port().unwrap();
    let observer = Node::open("observer", &pki.session(SessionConfig::router_on(port))).unwrap();
    Bus {
        pki,
        port,
        observer,
    }
}

fn camera_run(b: &Bus, source: &str) -> Proc {
    let connect = bus::session::loopback_endpoint(b.port);
    let child = Command::new(env!("CARGO_BIN_EXE_camera"))
        .args(["run", "--mode", "client", "--connect", &connect])
        .args(["--pki", &b.pki.dir().display().to_string()])
        .args([
            "--camera",
            "wrist",
            "--source",
            source,
            "--max-wall-s",
            "60",
        ])
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    Proc(child)
}

/// The images that arrive within `span`, once the first has, each with the wall clock when it was read.
fn images_for(sub: &bus::Subscriber<Image>, span: Duration) -> Vec<(Received<Image>, Time)> {
    let first = sub
        .recv_timeout(Duration::from_secs(20))
        .expect("the camera's first image");
    let mut got = vec![(first, WallClock.now())];
    let end = Instant::now() + span;
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        if let Some(r) = sub.recv_timeout(left) {
            got.push((r, WallClock.now()));
        }
    }
    got
}

fn check_images(got: &[(Received<Image>, Time)], span: Duration) {
    let rate = (got.len() - 1) as f64 / span.as_secs_f64();
    assert!(
        (7.0..=11.0).contains(&rate),
        "{rate:.1} images/s at --fps 10"
    );
    for pair in got.windows(2) {
        assert!(
            pair[1].0.msg.header.stamp > pair[0].0.msg.header.stamp,
            "stamps move forward"
        );
    }
    for (r, read) in got {
        let m = &r.msg;
        assert_eq!((m.width, m.height, m.encoding.as_str()), (84, 84, "rgb8"));
        assert_eq!(m.data.len(), 84 * 84 * 3);
        assert!(
            m.data.iter().any(|&v| v != m.data[0]),
            "a picture, not a flat frame"
        );
        let age = read.seconds_since(m.header.stamp);
        assert!(
            (0.0..0.5).contains(&age),
            "stamped {age} s before it was read"
        );
    }
}

/// GStreamer's colour bars scrolling sideways: every frame differs from the last and every centre crop of one
/// is a picture. (The moving ball of `pattern=ball` is cropped away at the ends of its path, where a 320 x 240
/// frame's centre square leaves it out: flat frames from a healthy camera.)
const SCROLLING_BARS: &str = "videotestsrc is-live=true pattern=smpte horizontal-speed=4";

#[test]
fn the_test_pattern_arrives_at_the_policy_s_size_and_rate() {
    let b = bus();
    let sub = b
        .observer
        .subscriber::<Image>(
            &b.observer.keys().camera_image(bus::Camera::Wrist),
            Delivery::Fifo(256),
        )
        .unwrap();
    let _camera = camera_run(&b, SCROLLING_BARS);
    let span = Duration::from_secs(3);
    check_images(&images_for(&sub, span), span);
}

fn rtsp_server(port: u16) -> Proc {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/rtsp_server.py");
    let mut child = Command::new("/usr/bin/python3")
        .arg(script)
        .args(["--port", &port.to_string(), "--seconds", "60"])
        .args(["--source", SCROLLING_BARS])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(child.stdout.as_mut().unwrap()),
        &mut line,
    )
    .unwrap();
    assert_eq!(line.trim(), "serving", "the RTSP server did not start");
    Proc(child)
}

/// Waits up to `limit` for `code` on the camera's status; when it came.
fn status_code(sub: &bus::Subscriber<Status>, code: &str, limit: Duration) -> Option<Instant> {
    let end = Instant::now() + limit;
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        match sub.recv_timeout(left) {
            Some(r) if r.msg.code == code => return Some(r.arrived),
            _ => {}
        }
    }
    None
}

#[test]
fn an_rtsp_camera_is_read_reported_when_it_dies_and_recovered_when_it_returns() {
    let b = bus();
    let keys = b.observer.keys().clone();
    let images = b
        .observer
        .subscriber::<Image>(&keys.camera_image(bus::Camera::Wrist), Delivery::Fifo(256))
        .unwrap();
    let status = b
        .observer
        .subscriber::<Status>(&keys.status("camera_wrist").unwrap(), Delivery::Fifo(256))
        .unwrap();
    let rtsp_port = bus::session::free_loopback_port().unwrap();
    let server = rtsp_server(rtsp_port);
    let source = format!(
        "rtspsrc location=rtsp://127.0.0.1:{rtsp_port}/test latency=0 protocols=tcp ! rtpjpegdepay ! jpegdec"
    );
    let _camera = camera_run(&b, &source);
    let span = Duration::from_secs(3);
    check_images(&images_for(&images, span), span);

    drop(server);
    let killed = Instant::now();
    let stalled = status_code(&status, "camera_stalled", Duration::from_secs(5))
        .expect("the dead RTSP server is reported");
    let after = stalled.duration_since(killed);
    assert!(
        after < Duration::from_secs(1),
        "reported {after:?} after the server died"
    );
    images.drain();
    assert!(
        images.recv_timeout(Duration::from_millis(500)).is_none(),
        "a stalled camera repeats no frame"
    );

    let _server = rtsp_server(rtsp_port);
    status_code(&status, "camera_recovered", Duration::from_secs(15))
        .expect("the camera recovers when the RTSP server is back");
    images.drain();
    check_images(&images_for(&images, span), span);
}
