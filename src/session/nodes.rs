//! One builder per kind of process of a session: the arguments each binary is started with, written once
//! for `stack up`, `stack eval` and the tests.

use std::path::Path;

use bus::session::loopback_endpoint;
use policy::sampler::{flag_value, InitialNoise, SamplerKind};
use sim::Task;

use super::plan::NodeSpec;

/// How every node of one session reaches the bus: the router's loopback port, the security flags each is
/// given (`--pki DIR`, `--insecure`, or none for each process's default PKI), and whether the session is
/// lock-stepped on simulated time.
#[derive(Debug, Clone)]
pub struct Bus {
    pub port: u16,
    pub security: Vec<String>,
    pub lockstep: bool,
}

impl Bus {
    /// The router's endpoint.
    pub fn hub(&self) -> String {
        loopback_endpoint(self.port)
    }

    /// A client of the router: `verb` and its own flags, then the bus flags.
    fn client(&self, name: &str, binary: &str, verb: &[String]) -> NodeSpec {
        let mut args = verb.to_vec();
        args.extend(strings(&["--mode", "client", "--connect", &self.hub()]));
        args.extend(self.security.iter().cloned());
        if self.lockstep {
            args.push("--lockstep".into());
        }
        NodeSpec {
            name: name.into(),
            binary: binary.into(),
            args,
            router: false,
            lockstepped: self.lockstep,
            announces: true,
            netns: None,
        }
    }
}

fn strings(s: &[&str]) -> Vec<String> {
    s.iter().map(|s| s.to_string()).collect()
}

/// The simulator's clock in a session.
#[derive(Debug, Clone)]
pub enum SimClock {
    /// Wall time, as the hardware it stands in for.
    Real,
    /// Simulated time, each tick waiting for these nodes.
    Lockstep(Vec<String>),
}

/// What the simulator serves.
#[derive(Debug, Clone)]
pub struct SimScene {
    pub task: Task,
    /// Camera images' side (the policy's encoder input).
    pub image_size: usize,
    /// Endpoints the router listens on besides the loopback hub (e.g. the robot's end of a link).
    pub also_listen: Vec<String>,
    /// Stop after this many seconds of wall time (tests; none: until stopped).
    pub max_wall_s: Option<u32>,
}

/// `sim serve` as the session's router.
pub fn sim(bus: &Bus, scene: &SimScene, clock: &SimClock) -> NodeSpec {
    let mut args = strings(&["serve", "--mode", "router", "--listen", &bus.hub()]);
    for endpoint in &scene.also_listen {
        args.extend(strings(&["--listen", endpoint]));
    }
    args.extend(bus.security.iter().cloned());
    match clock {
        SimClock::Real => args.extend(strings(&["--clock", "real"])),
        SimClock::Lockstep(members) => args.extend(strings(&[
            "--clock",
            "sim",
            "--lockstep",
            &members.join(","),
            // Longer than any chunk takes (Heun here: ~7 s): a dead node is noticed by its liveliness,
            // not by this timeout, and going on without a slow one would break the lockstep.
            "--lockstep-timeout-ms",
            "30000",
        ])),
    }
    let size = format!("{0}x{0}", scene.image_size);
    args.extend(strings(&[
        "--task",
        &scene.task.to_string(),
        "--image-size",
        &size,
    ]));
    if let Some(limit) = scene.max_wall_s {
        args.extend(strings(&["--max-wall-s", &limit.to_string()]));
    }
    NodeSpec {
        name: sim::server::NODE_NAME.into(),
        binary: "sim".into(),
        args,
        router: true,
        lockstepped: false,
        announces: true,
        netns: None,
    }
}

/// `base run` or `arm run`, obeying `controller` until an episode event says otherwise (`none`: nobody).
pub fn daemon(bus: &Bus, daemon: &str, controller: &str) -> NodeSpec {
    bus.client(
        daemon,
        daemon,
        &strings(&["run", "--controller", controller]),
    )
}

/// `executor run`, playing `n_action_steps` rows of each chunk, blending `blend_rows` at a switch.
pub fn executor(bus: &Bus, n_action_steps: usize, blend_rows: usize) -> NodeSpec {
    bus.client(
        executor::node::NODE_NAME,
        "executor",
        &strings(&[
            "run",
            "--n-action-steps",
            &n_action_steps.to_string(),
            "--blend-rows",
            &blend_rows.to_string(),
        ]),
    )
}

/// `replay record` keeping every episode's `.rrd` (with the simulator's scene) in `rrd_dir`.
pub fn recorder(bus: &Bus, rrd_dir: &Path) -> NodeSpec {
    bus.client(
        replay::recorder::NODE_NAME,
        "replay",
        &strings(&[
            "record",
            "--sim-scene",
            "--rrd-dir",
            &rrd_dir.display().to_string(),
        ]),
    )
}

/// What the policy server runs.
#[derive(Debug, Clone)]
pub struct PolicyOptions<'a> {
    pub ckpt: &'a Path,
    pub sampler: SamplerKind,
    pub seed: u64,
    pub initial: InitialNoise,
    pub dtype: &'a str,
    pub device: &'a str,
    pub n_action_steps: usize,
    /// At most this many rows of the running chunk given to a prefix-conditioned network (None: the
    /// checkpoint's).
    pub prefix_rows: Option<usize>,
    /// Testing only: each chunk held this long before it is published.
    pub inject_delay_ms: u64,
}

/// `policy serve`.
pub fn policy(bus: &Bus, o: &PolicyOptions) -> NodeSpec {
    let mut args = strings(&[
        "serve",
        "--inject-delay-ms",
        &o.inject_delay_ms.to_string(),
        "--ckpt",
        &o.ckpt.display().to_string(),
        "--sampler",
        &flag_value(o.sampler),
        "--seed",
        &o.seed.to_string(),
        "--initial",
        &flag_value(o.initial),
        "--dtype",
        o.dtype,
        "--device",
        o.device,
        "--n-action-steps",
        &o.n_action_steps.to_string(),
    ]);
    if let Some(rows) = o.prefix_rows {
        args.extend(strings(&["--prefix-rows", &rows.to_string()]));
    }
    bus.client(policy::serve::NODE_NAME, "policy", &args)
}

/// `bus delay-proxy` in namespace `netns`: accepts on its loopback `port` (where the nodes there connect,
/// as to the hub) and relays to `upstream` with `delay_ms` (+ up to `jitter_ms`) each way.
pub fn delay_proxy(
    netns: &str,
    port: u16,
    upstream: &str,
    delay_ms: f64,
    jitter_ms: f64,
) -> NodeSpec {
    NodeSpec {
        name: "link".into(),
        binary: "bus".into(),
        args: strings(&[
            "delay-proxy",
            "--listen",
            &format!("127.0.0.1:{port}"),
            "--upstream",
            upstream,
            "--delay-ms",
            &delay_ms.to_string(),
            "--jitter-ms",
            &jitter_ms.to_string(),
        ]),
        router: false,
        lockstepped: false,
        announces: false,
        netns: Some(netns.into()),
    }
}
