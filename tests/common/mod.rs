//! Helpers of the cross-process tests: the workspace's binaries as child processes that never outlive a test.

#![allow(dead_code)] // each test file uses its own subset

mod rollouts;
// Each test file uses its own subset (as `dead_code` above).
#[allow(unused_imports)]
pub use rollouts::*;

use std::io::Read;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A workspace binary built next to `stack` (`cargo test --workspace` builds them all).
pub fn binary(name: &str) -> PathBuf {
    let stack = PathBuf::from(env!("CARGO_BIN_EXE_stack"));
    let path = stack.with_file_name(name);
    assert!(
        path.is_file(),
        "{} is missing: build the workspace's binaries (cargo test --workspace)",
        path.display()
    );
    path
}

/// The home (`TIDYBOT_HOME`) of every process these tests start: their default PKI is made there on first
/// use, inside the target directory rather than the user's. Named after the identities it must hold, so a
/// target directory kept from before a change of `LOCAL_IDENTITIES` gets a new one.
pub fn test_home() -> PathBuf {
    use std::hash::{Hash, Hasher};
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    format!("{:?}", bus::pki::LOCAL_IDENTITIES).hash(&mut hasher);
    PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("tidybot-home-{:016x}", hasher.finish()))
}

/// The PKI of [`test_home`], made by this test process (so it holds the identities this build names, not
/// those of whichever child process got there first).
pub fn test_pki() -> PathBuf {
    let dir = test_home().join("pki");
    bus::pki::Pki::provision_local(&dir, bus::keys::DEFAULT_ROBOT).expect("the tests' PKI");
    dir
}

/// `config` authenticating as the processes started here do (their default PKI in [`test_home`]).
pub fn session(config: bus::SessionConfig) -> bus::SessionConfig {
    config.with_pki(test_pki())
}

/// A child process that is killed if the test ends before it exits.
pub struct Proc(Child);

/// `program` as the tests start every process of the stack: on the secure default, in the tests' own home
/// (its PKI made first), whatever the environment says; no stdin.
pub fn command(program: &std::path::Path) -> Command {
    test_pki();
    let mut command = Command::new(program);
    command
        .env("TIDYBOT_HOME", test_home())
        .env_remove("TIDYBOT_PKI")
        .env_remove("TIDYBOT_INSECURE")
        .stdin(Stdio::null());
    command
}

impl From<Child> for Proc {
    fn from(child: Child) -> Self {
        Self(child)
    }
}

impl Proc {
    pub fn spawn(program: &std::path::Path, args: &[&str]) -> Self {
        let child = command(program)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("{} starts: {e}", program.display()));
        Proc(child)
    }

    /// The `stack` launcher with `args`.
    pub fn stack(args: &[&str]) -> Self {
        Self::spawn(std::path::Path::new(env!("CARGO_BIN_EXE_stack")), args)
    }

    pub fn child(&mut self) -> &mut Child {
        &mut self.0
    }

    /// Waits for exit, failing the test after `limit`.
    pub fn wait(&mut self, limit: Duration) -> std::process::ExitStatus {
        wait_for_exit(&mut self.0, limit, "process")
    }

    /// [`Proc::finish`] of a launcher whose processes log into `logs`: a failure's message carries the end
    /// of every log there (the directory is a temporary one, gone once the test has failed).
    pub fn finish_or_show_logs(self, limit: Duration, logs: &std::path::Path) -> serde_json::Value {
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.finish(limit)));
        match outcome {
            Ok((true, json)) => json,
            Ok((_, json)) => panic!("failed: {json}{}", log_tails(logs)),
            Err(_) => panic!("failed: no JSON summary{}", log_tails(logs)),
        }
    }

    /// [`Proc::wait`] of a launcher whose processes log into `logs`, failing the test with the end of every
    /// log there unless it exits successfully.
    pub fn succeed_or_show_logs(&mut self, limit: Duration, logs: &std::path::Path) {
        let status = self.wait(limit);
        assert!(status.success(), "failed ({status}){}", log_tails(logs));
    }

    /// Waits (bounded) for exit and parses the last stdout line as JSON.
    pub fn finish(mut self, limit: Duration) -> (bool, serde_json::Value) {
        let status = self.wait(limit);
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

/// The last 3000 bytes of every log file in `logs`, each under its path.
fn log_tails(logs: &std::path::Path) -> String {
    let mut tails = String::new();
    for entry in std::fs::read_dir(logs).into_iter().flatten().flatten() {
        let text = std::fs::read_to_string(entry.path()).unwrap_or_default();
        let start = text.len().saturating_sub(3000);
        let start = (start..text.len())
            .find(|&i| text.is_char_boundary(i))
            .unwrap_or(0);
        tails += &format!("\n== {} ==\n{}", entry.path().display(), &text[start..]);
    }
    tails
}

/// Waits for `child` (`what`, for the failure message) to exit, failing the test after `limit`.
pub fn wait_for_exit(child: &mut Child, limit: Duration, what: &str) -> std::process::ExitStatus {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(
            Instant::now() < deadline,
            "`{what}` did not finish in {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A client session of the router on `port`, retried until the router (a process just started) listens.
pub fn client_when_up(name: &str, port: u16, limit: Duration) -> bus::Node {
    bus::Node::open_when_up(name, &session(bus::SessionConfig::client_of(port)), limit)
        .unwrap_or_else(|err| panic!("no router on port {port} after {limit:?}: {err}"))
}

/// Fills the dataset at `out` with `episodes` scripted-expert demonstrations of `task` from scene `seed` on
/// (`teleop collect --expert`) and checks that every one was kept.
pub fn collect_expert(task: &str, seed: u64, episodes: u64, out: &std::path::Path) {
    let (ok, collected) = Proc::spawn(
        &binary("teleop"),
        &[
            "collect",
            "--expert",
            "--episodes",
            &episodes.to_string(),
            "--task",
            task,
            "--seed",
            &seed.to_string(),
            "--out",
            out.to_str().unwrap(),
        ],
    )
    .finish(Duration::from_secs(120 * episodes));
    assert!(ok && collected["collected"] == episodes, "{collected}");
}

/// The robot session's plan on loopback `port`, as `stack up robot --port PORT EXTRA... --print` gives it:
/// the tests start the robot's processes from the same description as `stack up` and `stack eval`.
pub fn robot_plan(port: u16, extra: &[&str]) -> serde_json::Value {
    let port = port.to_string();
    let args = [&["up", "robot", "--print", "--port", &port][..], extra].concat();
    let output = command(&binary("stack"))
        .args(&args)
        .output()
        .expect("stack up runs");
    assert!(
        output.status.success(),
        "stack up {args:?}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).expect("a plan in JSON")
}

/// The robot side as the README starts it (`stack up robot`'s plan, teleop in control): `sim serve` as the
/// router, then `daemons` (of `base`, `arm`) as its clients, with the teleoperator's session alive on it
/// (the daemons take commands only from a controller that is alive) once every process is up.
pub struct RobotSide {
    pub port: u16,
    pub plan: serde_json::Value,
    pub sim: Proc,
    /// The daemons by name, taken out to kill or restart one.
    pub daemons: std::collections::BTreeMap<String, Proc>,
    pub teleop: bus::Node,
    pub alive: bus::liveliness::AliveToken,
}

pub fn robot_side(daemons: &[&str]) -> RobotSide {
    let limit = Duration::from_secs(60);
    let port = bus::session::free_loopback_port().unwrap();
    let plan = robot_plan(port, &["--controller", "teleop", "--max-wall-s", "120"]);
    let sim = start_node(&plan, "sim");
    // The daemons start once the hub listens (a client cannot open a session without its router).
    let teleop = client_when_up("teleop", port, limit);
    let daemons: std::collections::BTreeMap<String, Proc> = daemons
        .iter()
        .map(|&name| (name.to_string(), start_node(&plan, name)))
        .collect();
    let alive = teleop.declare_alive().unwrap();
    let watch = teleop.watch_alive().unwrap();
    for node in std::iter::once("sim").chain(daemons.keys().map(String::as_str)) {
        assert!(watch.wait_for(node, true, limit), "{node} never came up");
    }
    RobotSide {
        port,
        plan,
        sim,
        daemons,
        teleop,
        alive,
    }
}

/// Node `name` of `plan` started as `stack up` starts it (its binary, its arguments).
pub fn start_node(plan: &serde_json::Value, name: &str) -> Proc {
    start_node_with(plan, name, &[])
}

/// [`start_node`] with `extra` arguments after the plan's.
pub fn start_node_with(plan: &serde_json::Value, name: &str, extra: &[&str]) -> Proc {
    let node = plan["nodes"]
        .as_array()
        .and_then(|nodes| nodes.iter().find(|n| n["name"] == name))
        .unwrap_or_else(|| panic!("the plan has no node {name}: {plan}"));
    let mut args: Vec<&str> = node["args"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    args.extend(extra);
    Proc::spawn(&binary(node["binary"].as_str().unwrap()), &args)
}

/// The children of process `pid` whose executable is named `name` (from /proc).
pub fn children_named(pid: u32, name: &str) -> Vec<u32> {
    children(pid)
        .into_iter()
        .filter(|(_, comm)| comm == name)
        .map(|(child, _)| child)
        .collect()
}

/// Process `pid`'s executable name and the fields after it (state, ppid, ...) from /proc/PID/stat.
pub fn stat(pid: u32) -> Option<(String, Vec<String>)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // pid (comm) state ppid ...: comm may hold spaces, so split after its closing parenthesis.
    let (open, close) = (stat.find('(')?, stat.rfind(')')?);
    let rest = stat[close + 1..]
        .split_whitespace()
        .map(String::from)
        .collect();
    Some((stat[open + 1..close].to_string(), rest))
}

/// Whether process `pid` still runs (a zombie waiting for its reaper does not).
pub fn running(pid: u32) -> bool {
    stat(pid).is_some_and(|(_, rest)| rest.first().is_some_and(|state| state != "Z"))
}

/// The children of process `pid` with their executable names (from /proc).
pub fn children(pid: u32) -> Vec<(u32, String)> {
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|entry| entry.file_name().to_string_lossy().parse::<u32>().ok())
        .filter_map(|child| {
            let (comm, rest) = stat(child)?;
            (rest.get(1) == Some(&pid.to_string())).then_some((child, comm))
        })
        .collect()
}

/// `sim serve` as the robot's router on `hub` (lift_cube, wall clock), then `extra`.
pub fn sim_router(hub: &str, extra: &[&str]) -> Proc {
    let args = [
        "serve",
        "--mode",
        "router",
        "--listen",
        hub,
        "--task",
        "lift_cube",
    ];
    Proc::spawn(&binary("sim"), &[&args[..], extra].concat())
}

/// A teleoperator's view of the robot: both daemons' states in (`delivery`), its commands out on its own keys.
pub struct Teleoperator {
    pub base_state: bus::Subscriber<bus::msg::tidybot_msgs::BaseState>,
    pub arm_state: bus::Subscriber<bus::msg::tidybot_msgs::ArmState>,
    pub base_cmd: bus::Publisher<bus::msg::tidybot_msgs::BaseCommand>,
    pub arm_cmd: bus::Publisher<bus::msg::tidybot_msgs::ArmCommand>,
}

impl Teleoperator {
    /// On `node` (identity `teleop`), as controller `teleop`.
    pub fn on(node: &bus::Node, delivery: bus::Delivery) -> Self {
        let keys = node.keys();
        let command = bus::Qos::COMMAND;
        Self {
            base_state: node.subscriber(&keys.base_state(), delivery).unwrap(),
            arm_state: node.subscriber(&keys.arm_state(), delivery).unwrap(),
            base_cmd: node
                .publisher(&keys.base_cmd_from("teleop").unwrap(), command)
                .unwrap(),
            arm_cmd: node
                .publisher(&keys.arm_cmd_from("teleop").unwrap(), command)
                .unwrap(),
        }
    }
}

/// The python of the venv `scripts/setup-venv.sh NAME` keeps outside the clone (made on first use: minutes
/// the first time, nothing after).
pub fn venv_python(name: &str) -> String {
    let setup = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/setup-venv.sh");
    let out = Command::new(&setup)
        .arg(name)
        .output()
        .expect("setup-venv.sh runs");
    assert!(
        out.status.success(),
        "setup-venv.sh {name}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    stdout.lines().last().unwrap().to_string()
}
