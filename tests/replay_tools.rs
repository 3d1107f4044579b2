//! Reviewing a recorded demonstration: `replay show` writes it as a recording the official rerun CLI opens
//! with cameras, state and action; `replay run` plays its recorded actions in the simulator on the scene it
//! was recorded on, and the task succeeds again.

mod common;

use std::path::Path;
use std::time::Duration;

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

    // A missing episode is a clear error, not a panic.
    let missing = std::process::Command::new(binary("replay"))
        .args(["run", data.to_str().unwrap(), "7", "--seed", "1003"])
        .output()
        .unwrap();
    assert!(!missing.status.success());
    let stderr = String::from_utf8_lossy(&missing.stderr);
    assert!(stderr.contains("no episode 7"), "{stderr}");
}
