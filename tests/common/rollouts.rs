//! `stack eval` of the committed checkpoint as the tests start it, and the processes of a rollout killed
//! mid-episode (the fault-injection helpers of tests/closed_loop.rs and tests/wall_clock.rs).

use std::process::{Command, Stdio};
use std::time::Duration;

use super::{children, children_named, command, running, Proc};

/// `stack eval`'s arguments for the committed checkpoint: CP-1 on `episodes` `lift_cube` scenes into `out`,
/// then `extra`.
pub fn committed_eval_args(out: &std::path::Path, episodes: &str, extra: &[&str]) -> Vec<String> {
    let ckpt =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/lite-cp-lift-cube");
    let args = [
        "eval",
        "--ckpt",
        ckpt.to_str().unwrap(),
        "--sampler",
        "cp1",
        "--task",
        "lift_cube",
        "--episodes",
        episodes,
        "--out",
        out.to_str().unwrap(),
    ];
    args.iter().chain(extra).map(|a| a.to_string()).collect()
}

/// Starts `stack eval` on the committed checkpoint (CP-1, `lift_cube`, then `extra`) and waits until its
/// first rollout runs.
pub fn eval_rolling(out: &std::path::Path, episodes: &str, extra: &[&str]) -> Proc {
    eval_rolling_to(out, episodes, extra, Stdio::inherit())
}

/// [`eval_rolling`] with the evaluation's standard error going to `stderr`.
pub fn eval_rolling_to(
    out: &std::path::Path,
    episodes: &str,
    extra: &[&str],
    stderr: Stdio,
) -> Proc {
    let args = committed_eval_args(out, episodes, extra);
    let mut eval = Proc(
        command(std::path::Path::new(env!("CARGO_BIN_EXE_stack")))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .expect("stack starts"),
    );
    // The first episode's recording is open once its rollout runs.
    let rolling = || {
        std::fs::read_dir(out)
            .map(|d| {
                d.flatten()
                    .any(|e| e.file_name().to_string_lossy().ends_with(".partial.rrd"))
            })
            .unwrap_or(false)
    };
    wait_while_running(&mut eval, Duration::from_secs(180), "started", rolling);
    eval
}

/// Waits until `done`, failing the test if `eval` ends first or `limit` passes ("the first episode never
/// `what`").
fn wait_while_running(eval: &mut Proc, limit: Duration, what: &str, done: impl Fn() -> bool) {
    let deadline = std::time::Instant::now() + limit;
    while !done() {
        assert!(
            std::time::Instant::now() < deadline,
            "the first episode never {what}"
        );
        assert!(
            eval.child().try_wait().unwrap().is_none(),
            "eval ended early"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Sends SIGKILL to process `pid`.
fn sigkill(pid: u32) {
    let killed = Command::new("kill")
        .args(["-KILL", &pid.to_string()])
        .status()
        .unwrap();
    assert!(killed.success(), "kill -KILL {pid}");
}

/// Kills (SIGKILL) the simulator, the robot and its router, of a `stack eval` into `out` started by
/// [`eval_rolling_to`] with its standard error in `stderr`, in its second episode: asserts that the
/// evaluation ends within `within` with an error that names the simulator and where the finished episode's
/// result is, that `out/episodes.jsonl` holds it, and that none of its processes is left.
pub fn kill_the_simulator_mid_rollout(
    mut eval: Proc,
    out: &std::path::Path,
    stderr: &std::path::Path,
    within: Duration,
) {
    let pid = eval.child().id();
    let journal = out.join("episodes.jsonl");
    let finished = || {
        std::fs::read_to_string(&journal)
            .map(|text| text.lines().count())
            .unwrap_or(0)
    };
    wait_while_running(&mut eval, Duration::from_secs(120), "finished", || {
        finished() >= 1
    });
    std::thread::sleep(Duration::from_millis(300));
    let processes: Vec<u32> = children(pid).into_iter().map(|(p, _)| p).collect();
    let sims = children_named(pid, "sim");
    assert_eq!(sims.len(), 1, "one simulator: {sims:?}");
    sigkill(sims[0]);
    let status = eval.wait(within);
    let said = std::fs::read_to_string(stderr).unwrap();
    assert!(!status.success(), "{said}");
    assert!(
        said.contains("sim exited") || said.contains("simulator (the robot's router) is gone"),
        "the error names the simulator: {said}"
    );
    assert!(
        said.contains("the 1 finished before it are in"),
        "the error says where the finished episode is: {said}"
    );
    let text = std::fs::read_to_string(&journal).unwrap();
    let kept: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line per episode"))
        .collect();
    assert_eq!(kept.len(), 1, "{text}");
    assert!(
        kept[0]["seed"].is_u64() && kept[0]["steps"].as_u64() > Some(0),
        "{text}"
    );
    // The launcher's children die with it (PR_SET_PDEATHSIG) or were stopped by it.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while processes.iter().any(|&p| running(p)) {
        assert!(
            std::time::Instant::now() < deadline,
            "processes left running: {:?}",
            processes
                .iter()
                .filter(|&&p| running(p))
                .collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Kills (SIGKILL) process `name` of a `stack eval` started by `eval_rolling` (`policy` or `executor`), a
/// chunk or two into its first episode, and returns the evaluation's summary once it ends; asserts that the
/// episode failed naming `what` died and that the daemons held the robot.
pub fn kill_mid_rollout(mut eval: Proc, name: &str, what: &str) -> serde_json::Value {
    let pid = eval.child().id();
    // Soon after the episode opened: lock-stepped, a whole `lift_cube` rollout of the committed student now
    // takes well under 1.5 s of wall time, so a later kill can come after the episode succeeded.
    std::thread::sleep(Duration::from_millis(300));
    let victims = children_named(pid, name);
    assert_eq!(victims.len(), 1, "one {name}: {victims:?}");
    sigkill(victims[0]);
    let (ok, summary) = eval.finish(Duration::from_secs(300));
    assert!(ok, "{summary}");
    let first = &summary["results"][0];
    assert_eq!(first["success"], false, "{first}");
    assert_eq!(
        first["failure"].as_str().unwrap(),
        format!("{what} died mid-rollout"),
        "{first}"
    );
    assert_eq!(
        first["robot_held"], true,
        "the daemons stopped the robot: {first}"
    );
    summary
}
