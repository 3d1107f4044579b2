//! The phone page in a real headless Chromium (Debian's `chromium`, installed by the test command) against
//! the simulator and both daemons over loopback: the page's own scripted session (`?selftest=1`) presses
//! Start, holds the on-screen arm and base controls (the clutch held while a button is down), sets the
//! gripper slider, sends one sample a second old, presses End and then Reset. The arm and base move as
//! commanded, the hand stays put in the world while the base drives, the stale sample is dropped and
//! counted, the buttons walk the episode state machine, and the recorder node writes the episode. The page is
//! served over HTTPS with a certificate of the robot's CA, and only to whoever holds the pairing token: a
//! client without it, or a socket opened from another Origin, is refused (checked with a TLS client that
//! trusts the robot's CA, and with a page from another origin in the same browser).

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use bus::msg::tidybot_msgs::ArmState;
use bus::Node;
use common::SimRobot;
use replay::recorder::{Recorder, RecorderConfig};
use teleop::web::{PageSecurity, StationStatus, WebTeleop};
use teleop::web_security::{PageCertificate, PairingToken};

/// The page's security as `teleop web` makes it by default: a certificate of the robot's CA, a new token.
fn page_security(robot: &SimRobot) -> PageSecurity {
    let hosts = ["localhost".to_string(), "127.0.0.1".to_string()];
    PageSecurity {
        certificate: PageCertificate::for_hosts(Some(robot.pki.dir()), &hosts).unwrap(),
        token: PairingToken::generate(),
    }
}

/// One HTTP/1.1 request over TLS to `address`, trusting only the robot's CA in `pki`; the response's head
/// and body as text.
fn https_request(pki: &std::path::Path, address: std::net::SocketAddr, request: &str) -> String {
    use rustls::pki_types::pem::PemObject;
    use std::io::{Read, Write};
    let mut roots = rustls::RootCertStore::empty();
    for cert in rustls::pki_types::CertificateDer::pem_file_iter(pki.join("ca.pem")).unwrap() {
        roots.add(cert.unwrap()).unwrap();
    }
    #[allow(deprecated)] // ring, as the page uses it
    let provider = std::sync::Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    let name = rustls::pki_types::ServerName::try_from(address.ip().to_string()).unwrap();
    let connection = rustls::ClientConnection::new(std::sync::Arc::new(config), name).unwrap();
    let tcp = std::net::TcpStream::connect(address).unwrap();
    tcp.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut tls = rustls::StreamOwned::new(connection, tcp);
    tls.write_all(request.as_bytes())
        .expect("TLS to the page (its certificate from the robot's CA)");
    let mut response = Vec::new();
    if request.contains("Upgrade: websocket") {
        // The connection stays open either way: the head is the answer.
        let mut chunk = [0u8; 1024];
        while !response.windows(4).any(|w| w == b"\r\n\r\n") {
            match tls.read(&mut chunk) {
                Ok(0) | Err(_) => break,
                Ok(n) => response.extend_from_slice(&chunk[..n]),
            }
        }
    } else {
        let _ = tls.read_to_end(&mut response);
    }
    String::from_utf8_lossy(&response).into_owned()
}

fn upgrade_request(address: std::net::SocketAddr, query: &str, origin: Option<&str>) -> String {
    let origin = origin
        .map(|o| format!("Origin: {o}\r\n"))
        .unwrap_or_default();
    format!(
        "GET /ws{query} HTTP/1.1\r\nHost: {address}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n{origin}\r\n"
    )
}

fn chromium() -> std::path::PathBuf {
    for name in ["chromium", "chromium-browser"] {
        if let Ok(out) = Command::new("sh")
            .args(["-c", &format!("command -v {name}")])
            .output()
        {
            let path = String::from_utf8_lossy(&out.stdout).trim().to_string();
            if out.status.success() && !path.is_empty() {
                return path.into();
            }
        }
    }
    panic!(
        "chromium is not installed: the test command (scripts/test.sh) installs Debian's chromium"
    );
}

/// Kills the browser when the test ends, however it ends.
struct Browser(std::process::Child);

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Headless Chromium on `url` with its own profile, accepting the page's certificate (a phone trusts the
/// robot's CA once; this browser is told not to ask).
fn headless_chromium(profile: &std::path::Path, url: &str) -> std::process::Child {
    Command::new(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--disable-background-timer-throttling",
            "--ignore-certificate-errors",
            &format!("--user-data-dir={}", profile.display()),
            url,
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromium starts")
}

/// A page on another origin (plain HTTP on another port) whose script opens a WebSocket to `target`.
struct EvilPage {
    address: std::net::SocketAddr,
    _server: std::thread::JoinHandle<()>,
}

impl EvilPage {
    fn serve(target: &str) -> Self {
        use std::io::{Read, Write};
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let address = listener.local_addr().unwrap();
        let body = format!(
            "<html><body><script>const ws = new WebSocket({target:?}); \
             ws.onopen = () => ws.send(JSON.stringify({{type: 'episode', action: 'start'}}));</script>\
             </body></html>"
        );
        let server = std::thread::spawn(move || {
            // Serves a few requests (the page, a favicon), then stops by itself.
            for stream in listener.incoming().take(4).flatten() {
                let mut stream = stream;
                let mut request = [0u8; 2048];
                let _ = stream.read(&mut request);
                let _ = write!(
                    stream,
                    "HTTP/1.1 200 OK\r\nContent-Type: text/html\r\nContent-Length: {}\r\n\
                     Connection: close\r\n\r\n{body}",
                    body.len()
                );
            }
        });
        Self {
            address,
            _server: server,
        }
    }

    fn url(&self) -> String {
        format!("http://{}/", self.address)
    }
}

fn wait_for(server: &WebTeleop, what: &str, ok: impl Fn(&StationStatus) -> bool) -> StationStatus {
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        let status = server.status();
        if ok(&status) {
            return status;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}: {status:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn the_phone_page_drives_the_simulated_robot_in_a_real_browser() {
    let robot = SimRobot::start(4);
    let tool_at_start = robot.tool_at_start;
    // The recorder node beside them, as an operator runs it (`replay record --dataset ...`).
    let recordings = tempfile::tempdir().unwrap();
    let recorder_config = RecorderConfig {
        rrd_dir: recordings.path().join("rrd"),
        dataset: Some(recordings.path().join("demos")),
        lockstep: false,
        sim_scene: true,
    };
    let recorder = {
        let flag = robot.stop.clone();
        let node = Node::open(replay::recorder::NODE_NAME, &robot.client()).unwrap();
        let mut recorder = Recorder::new(node, recorder_config).unwrap();
        std::thread::spawn(move || recorder.run(&flag).unwrap())
    };
    robot.wait_alive(&[replay::recorder::NODE_NAME]);

    let node = Node::open("teleop", &robot.client()).unwrap();
    let security = page_security(&robot);
    let token = security.token.clone();
    let server = WebTeleop::spawn(
        "127.0.0.1:0".parse().unwrap(),
        security,
        node,
        "lift_cube",
        4,
    )
    .unwrap();
    let address = server.address();

    // Without the token, or from another Origin, the socket is refused; with both, it opens.
    let own_origin = format!("https://{address}");
    let with_token = format!("?token={}", token.as_str());
    for (query, origin, wanted) in [
        ("", Some(own_origin.as_str()), "403"),
        (
            "?token=0123456789abcdef0123456789abcdef",
            Some(&own_origin),
            "403",
        ),
        (with_token.as_str(), Some("https://evil.example"), "403"),
        (with_token.as_str(), None, "403"),
        (with_token.as_str(), Some(&own_origin), "101"),
    ] {
        let response = https_request(
            robot.pki.dir(),
            address,
            &upgrade_request(address, query, origin),
        );
        assert!(
            response.starts_with(&format!("HTTP/1.1 {wanted}")),
            "{query} from {origin:?}: {response}"
        );
    }
    let page = |query: &str| {
        https_request(
            robot.pki.dir(),
            address,
            &format!("GET /{query} HTTP/1.1\r\nHost: {address}\r\nConnection: close\r\n\r\n"),
        )
    };
    assert!(
        page("").starts_with("HTTP/1.1 403"),
        "the page without its token"
    );
    assert!(page(&with_token).starts_with("HTTP/1.1 200"));
    assert_eq!(server.status().refused, 4);

    // A page from another origin in the operator's browser tries the socket with the token (as if it had
    // leaked): refused by its Origin. Then the real page, opened as `teleop web` prints it, drives.
    let evil = EvilPage::serve(&format!("wss://{address}/ws?token={}", token.as_str()));
    let profile = tempfile::tempdir().unwrap();
    let _evil_browser = Browser(headless_chromium(profile.path(), &evil.url()));
    let deadline = Instant::now() + Duration::from_secs(60);
    while server.status().refused < 5 {
        assert!(
            Instant::now() < deadline,
            "the other origin's socket never arrived"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(
        server.status().episode,
        "idle",
        "the other origin changed nothing"
    );

    let profile = tempfile::tempdir().unwrap();
    let url = format!("{}&selftest=1", server.url());
    let _browser = Browser(headless_chromium(profile.path(), &url));

    let ended = wait_for(&server, "the page to end its episode", |s| {
        s.episode.starts_with("ended")
    });
    let (base, arm) = robot.states(Duration::from_millis(300));
    assert_eq!(ended.malformed, 0, "{ended:?}");
    assert!(
        ended.stale >= 1,
        "the second-old sample was not dropped: {ended:?}"
    );
    assert!(ended.received >= 60, "{ended:?}");
    assert!(ended.commands_sent >= 60, "{ended:?}");
    // The base button drove the base forward ~0.15 m (1.5 s at 0.1 m/s).
    assert!(
        base.pose[0] > 0.08 && base.pose[1].abs() < 0.03,
        "base at {:?}",
        base.pose
    );
    // The arm button moved the tool ~0.15 m forward; then, while the base drove, the hand stayed where it
    // was in the world (the arm is on the base's centre axis and the base did not turn).
    let p = arm.tool_pose.position;
    let world_x = base.pose[0] + p.x;
    assert!(
        (world_x - (tool_at_start.x + 0.15)).abs() < 0.05,
        "tool at x {world_x:.3} in the world, started at {:.3}",
        tool_at_start.x
    );
    assert!(
        (p.z - tool_at_start.z).abs() < 0.03,
        "the tool moved in z: {p:?}"
    );
    assert!(arm.gripper > 0.5, "gripper at {}", arm.gripper);

    let reset = wait_for(&server, "the reset", |s| {
        s.episode == "idle" && s.episode_index == 1
    });
    assert!(reset.last_error.is_none(), "{reset:?}");
    // The STOP button engages the e-stop on the daemons, and its reset frees it.
    let stopped = wait_for(&server, "the STOP button", |s| s.estop.is_some());
    assert!(
        stopped
            .estop
            .as_deref()
            .unwrap_or_default()
            .contains("STOP button"),
        "{stopped:?}"
    );
    let (_, arm) = robot.states(Duration::from_millis(300));
    assert_eq!(
        arm.mode,
        ArmState::MODE_ESTOP,
        "the arm daemon did not stop"
    );
    wait_for(&server, "the e-stop's reset", |s| s.estop.is_none());

    drop(robot); // stops the daemons and the recorder
                 // The recorder wrote the teleoperated episode: the simulator judged it a failure (the self-test does
                 // not lift the cube), so it is a recording, not a demonstration.
    let recorded = recorder.join().unwrap();
    assert_eq!(recorded.episodes, 1, "{recorded:?}");
    let episode = recorded.last.as_ref().expect("the episode was recorded");
    assert!(
        episode.verdict.contains("judged it a failure"),
        "{episode:?}"
    );
    assert_eq!(episode.dataset_episode, None);
    assert!(episode.frames >= 20, "{episode:?}");
    let listing =
        replay::verify::rrd_with_rerun_cli(&episode.rrd, &replay::verify::default_rerun()).unwrap();
    for entity in ["camera/wrist", "state/base_x", "action/arm_pos_x", "events"] {
        assert!(listing.contains(entity), "{entity} missing:\n{listing}");
    }
}

/// `teleop web` as the README starts it (the binary, not the library): it comes up, serves the page over
/// HTTPS with a certificate of the robot's CA to the address it prints (with the pairing token) and to
/// nothing else, and stops when killed. It once panicked at start-up on a flag declared twice.
#[test]
fn teleop_web_starts_as_the_readme_says_and_serves_the_page() {
    use std::io::BufRead;
    let robot = SimRobot::start(5);
    let http = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let address = http.local_addr().unwrap();
    drop(http);
    let hub = bus::session::loopback_endpoint(robot.port);
    let mut child = Command::new(env!("CARGO_BIN_EXE_teleop"))
        .env("TIDYBOT_PKI", robot.pki.dir())
        .args([
            "web",
            "--mode",
            "client",
            "--connect",
            &hub,
            "--task",
            "lift_cube",
        ])
        .args(["--http", &address.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("teleop web starts");
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut said = Vec::new();
    while !said.iter().any(|l: &String| l.contains("on https://")) {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) => said.push(line),
            Err(_) => {
                let _ = child.kill();
                panic!(
                    "teleop web did not come up: {said:#?} (exit: {:?})",
                    child.try_wait()
                );
            }
        }
    }
    // The printed address carries the pairing token; the page opens with it and not without.
    let line = said.iter().find(|l| l.contains("on https://")).unwrap();
    let url = &line[line.find("https://").unwrap()..];
    assert!(line.contains("signed by the robot's CA"), "{line}");
    let query = &url[url.find('?').expect("a token in the address")..];
    let get = |query: &str| {
        https_request(
            robot.pki.dir(),
            address,
            &format!("GET /{query} HTTP/1.1\r\nHost: {address}\r\nConnection: close\r\n\r\n"),
        )
    };
    let page = get(query);
    let without = get("");
    let _ = child.kill();
    let _ = child.wait();
    assert!(without.starts_with("HTTP/1.1 403"), "{without}");
    assert!(page.starts_with("HTTP/1.1 200"), "{page}");
    assert!(
        page.contains("<html") && page.contains("/ws"),
        "not the teleop page: {page}"
    );
}
