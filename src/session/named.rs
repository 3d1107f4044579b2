//! The sessions the stack knows by name: `robot` (the robot's onboard processes against the simulator, what
//! `stack up robot` starts) and `eval` (what `stack eval` runs over the bus, with itself as the operator).

use policy::config::PolicyConfig;
use sim::Task;

use super::nodes::{self, Bus, PolicyOptions, SimClock, SimScene};
use super::plan::{NodeSpec, SessionPlan};
use crate::eval::{EvalArgs, EvalClock};

/// The operator's node name in an evaluation (this process); the simulator waits for it like for the others.
pub const EVAL_NODE: &str = "eval";

/// What the robot side runs with.
#[derive(Debug, Clone)]
pub struct RobotOptions {
    pub task: Task,
    pub image_size: usize,
    /// Rows of each chunk the executor plays.
    pub n_action_steps: usize,
    pub blend_rows: usize,
    /// Whom the daemons obey until an episode event names someone (`none`, `teleop`, ...).
    pub controller: String,
    pub also_listen: Vec<String>,
    pub max_wall_s: Option<u32>,
    /// Nodes the simulator waits for at every tick (its own among them lock-stepped too; others, such as
    /// `replay`, join as clients); empty: the wall clock.
    pub lockstep: Vec<String>,
}

/// The robot's onboard half against the simulator: `sim serve` as the router (standing in for the hardware
/// drivers), `base run`, `arm run` and `executor run`, on the wall clock unless `lockstep` names members. A
/// policy server (on the laptop) and an operator join it as clients.
pub fn robot(bus: &Bus, o: &RobotOptions) -> SessionPlan {
    let scene = SimScene {
        task: o.task,
        image_size: o.image_size,
        also_listen: o.also_listen.clone(),
        max_wall_s: o.max_wall_s,
    };
    // Each client built lock-stepped where the simulator waits for it.
    let client = |name: &str, build: &dyn Fn(&Bus) -> NodeSpec| {
        build(&Bus {
            lockstep: o.lockstep.iter().any(|n| n == name),
            ..bus.clone()
        })
    };
    let clock = match o.lockstep.is_empty() {
        true => SimClock::Real,
        false => SimClock::Lockstep(o.lockstep.clone()),
    };
    SessionPlan {
        name: "robot".into(),
        port: bus.port,
        nodes: vec![
            nodes::sim(bus, &scene, &clock),
            client("base", &|b| nodes::daemon(b, "base", &o.controller)),
            client("arm", &|b| nodes::daemon(b, "arm", &o.controller)),
            client(executor::node::NODE_NAME, &|b| {
                nodes::executor(b, o.n_action_steps, o.blend_rows)
            }),
        ],
    }
}

/// What `stack eval` runs over the bus: the simulator as the router, both daemons, the executor, the
/// recorder and the policy server, all lock-stepped with the simulator unless `--clock real` (then nothing
/// is), and with `--split-hosts` a delay proxy in the laptop's namespace, through which the policy server
/// there reaches the router across the link. `config` is the checkpoint's with the execution horizon it
/// deploys: the cameras render what its encoder takes, the executor plays as many rows per chunk as the
/// policy server waits between chunks.
pub fn evaluation(
    args: &EvalArgs,
    config: &PolicyConfig,
    port: u16,
    security: Vec<String>,
) -> SessionPlan {
    let bus = Bus {
        port,
        security,
        lockstep: args.clock == EvalClock::Sim,
    };
    let n_action_steps = config.n_action_steps;
    let mut clients = vec![
        nodes::daemon(&bus, "base", "none"),
        nodes::daemon(&bus, "arm", "none"),
        nodes::executor(&bus, n_action_steps, args.blend_rows),
        nodes::recorder(&bus, &args.out),
    ];
    let mut policy = nodes::policy(
        &bus,
        &PolicyOptions {
            ckpt: &args.ckpt,
            sampler: args.sampler,
            seed: args.scenes.seed,
            initial: args.initial,
            dtype: &args.dtype,
            device: &args.device,
            n_action_steps,
            prefix_rows: args.prefix_rows,
            inject_delay_ms: args.inject_delay_ms,
        },
    );
    // Two hosts: the router also listens on the robot's end of the link, and the policy server, in the
    // laptop's namespace, reaches it through a delay proxy there (its `--connect`, the hub's loopback address
    // and port, is the proxy in that namespace).
    let link_endpoint = format!("tcp/{}:{port}", crate::split_hosts::ROBOT_ADDRESS);
    let mut also_listen = Vec::new();
    if let Some(ns) = &args.hosts.policy_netns {
        also_listen.push(link_endpoint);
        clients.push(nodes::delay_proxy(
            ns,
            port,
            &format!("{}:{port}", crate::split_hosts::ROBOT_ADDRESS),
            args.hosts.link_delay_ms,
            args.hosts.link_jitter_ms,
        ));
        policy.netns = Some(ns.clone());
    }
    clients.push(policy);
    let clock = if bus.lockstep {
        let members = clients
            .iter()
            .filter(|n| n.lockstepped)
            .map(|n| n.name.clone())
            .chain([EVAL_NODE.to_string()])
            .collect();
        SimClock::Lockstep(members)
    } else {
        SimClock::Real
    };
    let scene = SimScene {
        task: args.scenes.task,
        image_size: config.observation.image_size,
        also_listen,
        max_wall_s: None,
    };
    let mut nodes = vec![nodes::sim(&bus, &scene, &clock)];
    nodes.extend(clients);
    SessionPlan {
        name: "eval".into(),
        port,
        nodes,
    }
}
