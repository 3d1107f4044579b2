//! The phone page's WebSocket handler (`teleop::web::Web::handle`, what every text frame reaches) fed any
//! lines of text, one frame per line, against a live station on an isolated loopback session: it answers
//! every frame with JSON and never panics. Seeds write `NOW` for the server's clock, so samples are fresh.
#![no_main]

use std::sync::{Mutex, OnceLock};

use bus::msg::geometry_msgs::Pose;
use bus::msg::tidybot_msgs::{ArmState, BaseState};
use bus::msg::Header;
use bus::{Node, Qos, SessionConfig};
use teleop::station::Station;
use teleop::web::Web;

/// The robot's side: its arm and base states at 10 Hz, so samples reach the clutch and the commands.
fn robot_states(robot: Node) {
    let keys = robot.keys().clone();
    let arm_state = robot.publisher::<ArmState>(&keys.arm_state(), Qos::STREAM);
    let base_state = robot.publisher::<BaseState>(&keys.base_state(), Qos::STREAM);
    let (Ok(arm_state), Ok(base_state)) = (arm_state, base_state) else {
        panic!("the robot's state publishers");
    };
    loop {
        let mut arm = ArmState {
            header: Header::new(Default::default(), "base_link"),
            tool_pose: Pose::new([0.5, 0.0, 0.3], [1.0, 0.0, 0.0, 0.0]),
            ..Default::default()
        };
        let mut base = BaseState::default();
        let _ = arm_state.publish(&mut arm);
        let _ = base_state.publish(&mut base);
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}

/// The station, on a session of its own beside the robot's.
fn web() -> &'static Mutex<Web> {
    static WEB: OnceLock<Mutex<Web>> = OnceLock::new();
    WEB.get_or_init(|| {
        let port = bus::session::free_loopback_port().expect("a free loopback port");
        let robot =
            Node::open("robot", &SessionConfig::listening_on(port).insecure()).expect("a session");
        std::thread::spawn(move || robot_states(robot));
        let station = Station::new(
            Node::open("teleop", &SessionConfig::connecting_to(port).insecure())
                .expect("a session"),
            "lift_cube",
            0,
        )
        .expect("a station");
        Mutex::new(Web::new(station))
    })
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    // WebSocket text frames are UTF-8; the server never sees anything else as text.
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let mut web = web().lock().unwrap_or_else(|p| p.into_inner());
    for frame in text.lines() {
        let frame = frame.replace("NOW", &format!("{:.3}", web.now_ms()));
        let reply = web.handle(&frame);
        assert!(
            reply.get("type").and_then(|t| t.as_str()).is_some(),
            "{reply}"
        );
    }
});
