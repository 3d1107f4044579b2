//! A stalled subscriber never stalls the robot (issue 27): the robot side as the README starts it (`sim
//! serve` as the router, `arm run`), a healthy viewer, and a second viewer that subscribes to the arm's
//! state and both cameras through a TCP relay written here, which then stops reading from the router (a
//! laptop whose process hangs, a link that stops draining). The router's queue towards it fills within a
//! second; the state streams and camera images are droppable on the wall clock (`Qos::STATE`,
//! `Qos::SENSOR`), so the router drops what that viewer cannot take, and the arm's control loop and the
//! healthy viewer's stream go on at the control rate. With blocking congestion control the router would
//! wait on the stalled link, and every stream it carries would stop with it.

mod common;

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU16, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use bus::msg::sensor_msgs::Image;
use bus::msg::tidybot_msgs::ArmState;
use bus::{Camera, Delivery};
use common::client_when_up;

/// A one-connection TCP relay to `upstream`; once `stall` is set it stops reading from the upstream side
/// (and so from the router), keeping both connections open. Its upstream socket's receive buffer is small,
/// so the router's kernel send buffer takes what the relay does not. Returns the relay's port and, once
/// connected, the local port of its connection to the router (to find that connection's send queue).
fn stalling_relay(upstream: u16, stall: Arc<AtomicBool>) -> (u16, Arc<AtomicU16>) {
    let upstream_local = Arc::new(AtomicU16::new(0));
    let local = upstream_local.clone();
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    std::thread::spawn(move || {
        let Ok((client, _)) = listener.accept() else {
            return;
        };
        let router = small_receive_buffer_connect(upstream);
        local.store(router.local_addr().unwrap().port(), Ordering::Relaxed);
        let (mut client_in, mut router_out) =
            (client.try_clone().unwrap(), router.try_clone().unwrap());
        // Client -> router, always (the stalled process's own sends are not what stalls).
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = client_in.read(&mut buf) {
                if n == 0 || router_out.write_all(&buf[..n]).is_err() {
                    break;
                }
            }
        });
        // Router -> client, until the stall; then nothing is read from the router again.
        let (mut router_in, mut client_out) = (router, client);
        let mut buf = [0u8; 4096];
        while !stall.load(Ordering::Relaxed) {
            match router_in.read(&mut buf) {
                Ok(0) | Err(_) => return,
                Ok(n) => {
                    if client_out.write_all(&buf[..n]).is_err() {
                        return;
                    }
                }
            }
        }
        // Hold both ends open, unread, until the test process ends.
        loop {
            std::thread::sleep(Duration::from_secs(3600));
        }
    });
    (port, upstream_local)
}

/// The bytes the router's socket on `router_port` holds unsent towards `peer_port` (`ss`'s Send-Q).
fn router_send_queue(router_port: u16, peer_port: u16) -> u64 {
    let out = std::process::Command::new("ss")
        .args(["-tnH", "state", "established"])
        .output()
        .expect("ss (iproute2) runs");
    let (local, peer) = (
        format!("127.0.0.1:{router_port}"),
        format!("127.0.0.1:{peer_port}"),
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .find_map(|line| {
            let f: Vec<&str> = line.split_whitespace().collect();
            (f.len() >= 4 && f[2] == local && f[3] == peer).then(|| f[1].parse().unwrap_or(0))
        })
        .unwrap_or(0)
}

/// A TCP connection to `127.0.0.1:port` whose receive buffer is set small before connecting (so the window
/// it offers stays small).
fn small_receive_buffer_connect(port: u16) -> TcpStream {
    // std offers no way to set SO_RCVBUF before connect: a socket made by hand, then handed to std.
    // SAFETY: plain socket calls on a descriptor this function owns until `from_raw_fd` takes it.
    unsafe {
        use std::os::fd::FromRawFd;
        let fd = libc::socket(libc::AF_INET, libc::SOCK_STREAM, 0);
        assert!(fd >= 0, "socket");
        let size: libc::c_int = 4096;
        let set = libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&size as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
        assert_eq!(set, 0, "SO_RCVBUF");
        let address = libc::sockaddr_in {
            sin_family: libc::AF_INET as libc::sa_family_t,
            sin_port: port.to_be(),
            sin_addr: libc::in_addr {
                s_addr: u32::from(std::net::Ipv4Addr::LOCALHOST).to_be(),
            },
            sin_zero: [0; 8],
        };
        let connected = libc::connect(
            fd,
            (&address as *const libc::sockaddr_in).cast(),
            std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t,
        );
        assert_eq!(connected, 0, "connect to the router");
        let stream = TcpStream::from_raw_fd(fd);
        assert!(stream.as_raw_fd() >= 0);
        stream
    }
}

/// The largest gap between consecutive arrivals (s).
fn largest_gap(arrivals: &[Instant]) -> f64 {
    arrivals
        .windows(2)
        .map(|w| (w[1] - w[0]).as_secs_f64())
        .fold(0.0, f64::max)
}

#[test]
fn a_subscriber_that_stops_reading_stalls_neither_the_arm_nor_the_other_subscribers() {
    let robot = common::robot_side(&["arm"]);
    let port = robot.port;
    let viewer = client_when_up("viewer", port, Duration::from_secs(60));
    let keys = viewer.keys().clone();
    let healthy = viewer
        .subscriber::<ArmState>(&keys.arm_state(), Delivery::Fifo(100_000))
        .unwrap();

    let stall = Arc::new(AtomicBool::new(false));
    let (relay, relay_upstream) = stalling_relay(port, stall.clone());
    let stalled = client_when_up("bus-recv", relay, Duration::from_secs(30));
    let stalled_state = stalled
        .subscriber::<ArmState>(&keys.arm_state(), Delivery::Latest(1))
        .unwrap();
    let _stalled_images: Vec<_> = Camera::ALL
        .iter()
        .map(|&c| {
            stalled
                .subscriber::<Image>(&keys.camera_image(c), Delivery::Latest(1))
                .unwrap()
        })
        .collect();
    assert!(
        stalled_state
            .recv_timeout(Duration::from_secs(10))
            .is_some(),
        "the relayed viewer receives before its stall"
    );

    let at_stall = healthy
        .drain()
        .last()
        .map(|r| r.msg.header.stamp.as_secs_f64())
        .expect("the healthy viewer receives");
    stall.store(true, Ordering::Relaxed);
    let started = Instant::now();
    // The router's kernel buffer towards the relay fills first (about 3 MB at the cameras' 0.45 MB/s), then
    // its own queue: a router that blocked on it would pause everything for its 5 s before closing the
    // link. 14 s covers both.
    let mut backed_up = 0;
    while started.elapsed() < Duration::from_secs(14) {
        std::thread::sleep(Duration::from_millis(500));
        let upstream = relay_upstream.load(Ordering::Relaxed);
        backed_up = backed_up.max(router_send_queue(port, upstream));
    }
    let states = healthy.drain();
    let arrivals: Vec<Instant> = states.iter().map(|r| r.arrived).collect();
    let span = started.elapsed().as_secs_f64();
    let rate = states.len() as f64 / span;
    let gap = largest_gap(&arrivals);
    // The stamps are the arm daemon's own: its loop went on at the control period (10 ms).
    let stamps: Vec<f64> = states
        .iter()
        .map(|r| r.msg.header.stamp.as_secs_f64())
        .collect();
    let stamp_gap = stamps.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    eprintln!(
        "with a stalled subscriber for {span:.1} s ({backed_up} bytes backed up in the router's socket): {} \
         arm states ({rate:.0}/s), largest arrival gap {:.0} ms, largest stamp gap {:.0} ms",
        states.len(),
        gap * 1e3,
        stamp_gap * 1e3
    );
    // The relay did stall the router's link: megabytes wait in the router's socket.
    assert!(
        backed_up > 1_000_000,
        "only {backed_up} bytes backed up towards the stalled viewer"
    );
    assert!(rate > 80.0, "the arm's state came at {rate:.0}/s");
    assert!(gap < 0.25, "the healthy viewer waited {gap:.3} s");
    assert!(stamp_gap < 0.25, "the arm's loop paused {stamp_gap:.3} s");
    // The stalled viewer did stall: the newest state it got was on its way at the stall (what the kernel's
    // buffers held), not one of the seconds after.
    let newest = stalled_state
        .drain()
        .last()
        .map_or(at_stall, |r| r.msg.header.stamp.as_secs_f64());
    assert!(
        newest < at_stall + 2.0,
        "the stalled viewer still received {:.1} s after its stall",
        newest - at_stall
    );
}
