//! Reviewing a recorded demonstration: `replay show` writes it as a recording the official rerun CLI opens
//! with cameras, state and action; `replay run` plays its recorded actions in the simulator on the scene it
//! was recorded on, and the task succeeds again, in an in-process simulator and over the bus to the daemons.

mod common;

use std::path::Path;
use std::time::Duration;

use bus::session::loopback_endpoint;
use common::{binary, Proc};

#[test]
fn a_recorded_expert_episode_shows_in_rerun_and_succeeds_again_when_replayed() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("demos");
    common::collect_expert("lift_cube", 1003, 1, &data);

    let out = tmp.path().join("episode0.rrd");
    let (ok, shown) = Proc::spawn(
        &binary("replay"),
        &[
            "show",
            data.to_str().unwrap(),
            "0",
            "--out",
            out.to_str().unwrap(),
        ],
    )
    .finish(Duration::from_secs(60));
    assert!(ok, "{shown}");
    assert_eq!(Path::new(shown["recording"].as_str().unwrap()), out);
    let listing =
        replay::verify::rrd_with_rerun_cli(&out, &replay::verify::default_rerun()).unwrap();
    for entity in [
        "camera/base",
        "camera/wrist",
        "state/arm_pos_z",
        "action/gripper",
        "world/tool_path",
        "events",
    ] {
        assert!(
            listing.contains(entity),
            "{entity} missing from {}",
            out.display()
        );
    }

    let (ok, replayed) = Proc::spawn(
        &binary("replay"),
        &["run", data.to_str().unwrap(), "0", "--seed", "1003"],
    )
    .finish(Duration::from_secs(120));
    assert!(ok, "{replayed}");
    assert_eq!(replayed["success"], true, "{replayed}");
    assert_eq!(replayed["task"], "lift_cube");
    assert!(replayed["actions"].as_u64().unwrap() > 10, "{replayed}");

    // The same episode played to the daemons over the bus, the simulator serving the hardware, all
    // lock-stepped on simulated time (an open-loop replay on the wall clock drifts on a loaded machine).
    let port = bus::session::free_loopback_port().unwrap();
    let hub = loopback_endpoint(port);
    let plan = common::robot_plan(
        port,
        &["--lockstep", "base,arm,replay", "--max-wall-s", "120"],
    );
    let _sim = common::start_node(&plan, "sim");
    let _observer = common::client_when_up("viewer", port, Duration::from_secs(30));
    let client = ["--mode", "client", "--connect", &hub];
    let (_base, _arm) = (
        common::start_node(&plan, "base"),
        common::start_node(&plan, "arm"),
    );
    let run_args = [
        &[
            "run",
            data.to_str().unwrap(),
            "0",
            "--seed",
            "1003",
            "--bus",
            "--lockstep",
        ][..],
        &client,
    ]
    .concat();
    let (ok, over_bus) = Proc::spawn(&binary("replay"), &run_args).finish(Duration::from_secs(120));
    assert!(ok, "{over_bus}");
    assert_eq!(
        (over_bus["success"].as_bool(), over_bus["judged"].as_bool()),
        (Some(true), Some(true)),
        "{over_bus}"
    );
    assert_eq!(over_bus["actions"], replayed["actions"]);
    // The daemons reproduce the recorded motion closely (open loop: no feedback corrects them).
    // Under 1 cm at the tool since the simulated servos follow the arm daemon's trajectory with its velocity
    // fed forward (up to 3.6 cm before, trailing it by the braking distance), and 3 mm at the base since the
    // base daemon drives to a pose on the stand-in's law (1.5 cm before, on its own trajectory); what is left
    // is the bus's tick of delay.
    assert!(
        over_bus["tool_error_m"].as_f64().unwrap() < 0.02,
        "{over_bus}"
    );
    assert!(
        over_bus["base_error_m"].as_f64().unwrap() < 0.01,
        "{over_bus}"
    );

    // A missing episode is a clear error, not a panic.
    let missing = std::process::Command::new(binary("replay"))
        .args(["run", data.to_str().unwrap(), "7", "--seed", "1003"])
        .output()
        .unwrap();
    assert!(!missing.status.success());
    let stderr = String::from_utf8_lossy(&missing.stderr);
    assert!(stderr.contains("no episode 7"), "{stderr}");
}
