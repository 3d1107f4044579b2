//! The processes of one evaluation session (the simulator as the router, the daemons, the executor, the policy
//! server, the recorder), their arguments and lock-step membership, started and stopped together.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use bus::session::{free_loopback_port, loopback_endpoint};
use bus::SessionConfig;
use policy::config::PolicyConfig;

use crate::eval::{EvalArgs, EvalClock};
use crate::launch_security::LaunchSecurity;
use crate::processes::ChildProcess;

/// The operator's node name; the simulator waits for it like for the others.
pub(crate) const EVAL_NODE: &str = "eval";
/// Every lock-stepped node of the session.
pub(crate) const LOCKSTEPPED: [&str; 6] = [
    "base",
    "arm",
    "executor",
    "policy",
    replay::recorder::NODE_NAME,
    EVAL_NODE,
];
/// How long a node may take to come up (the policy server loads its checkpoint first).
pub(crate) const START_LIMIT: Duration = Duration::from_secs(120);
/// After the policy server is lost, how long (simulated) the robot is watched before the episode ends.
pub(crate) const LOST_WATCH_S: f64 = 0.5;

/// The processes of one session, each stopped when this is dropped.
pub(crate) struct Processes {
    hub: String,
    logs: PathBuf,
    policy_args: Vec<String>,
    /// The laptop's network namespace, with `--split-hosts`.
    policy_netns: Option<String>,
    policy: Option<ChildProcess>,
    others: Vec<ChildProcess>,
    /// Restarts of the policy server so far (each gets its own log).
    policy_starts: usize,
}

impl Processes {
    /// The router's endpoint.
    pub(crate) fn hub(&self) -> &str {
        &self.hub
    }

    /// `config` is the checkpoint's (its execution horizon possibly overridden): the cameras render what its
    /// encoder takes, and the executor plays as many rows per chunk as the policy server waits between chunks.
    /// On `EvalClock::Real` nothing is lock-stepped: the simulator runs on the wall clock and every node
    /// acts on it as on a robot.
    /// Returns them with the session the operator joins them by.
    pub(crate) fn start(
        args: &EvalArgs,
        config: &PolicyConfig,
        logs: &Path,
    ) -> Result<(Self, SessionConfig)> {
        let (image_size, n_action_steps) = (config.observation.image_size, config.n_action_steps);
        let lockstep = args.clock == EvalClock::Sim;
        // The flag that lock-steps a node, where the session is lock-stepped.
        let lockstep_flag: &[&str] = if lockstep { &["--lockstep"] } else { &[] };
        std::fs::create_dir_all(logs).with_context(|| format!("creating {}", logs.display()))?;
        let security = LaunchSecurity::for_session(&args.security, &args.out)?;
        let security_args = security.child_args();
        let security_args: Vec<&str> = security_args.iter().map(String::as_str).collect();
        let port = free_loopback_port().context("finding a free loopback port")?;
        let hub = loopback_endpoint(port);
        let client = |extra: &[&str]| -> Vec<String> {
            [
                &["--mode", "client", "--connect", &hub][..],
                &security_args,
                extra,
            ]
            .concat()
            .iter()
            .map(|s| s.to_string())
            .collect()
        };
        let size = format!("{image_size}x{image_size}");
        let task = args.scenes.task.to_string();
        let lockstepped = LOCKSTEPPED.join(",");
        let clock_args: Vec<&str> = if lockstep {
            vec![
                "--clock",
                "sim",
                "--lockstep",
                &lockstepped,
                // Longer than any chunk takes (Heun here: ~7 s): a dead node is noticed by its
                // liveliness, not by this timeout, and going on without a slow one would break the lockstep.
                "--lockstep-timeout-ms",
                "30000",
            ]
        } else {
            vec!["--clock", "real"]
        };
        // Two hosts: the router also listens on the robot's end of the link, and the policy server, in the
        // laptop's namespace, reaches it through a delay proxy there.
        let link_endpoint = format!("tcp/{}:{port}", crate::split_hosts::ROBOT_ADDRESS);
        let link_listen: Vec<&str> = match &args.policy_netns {
            Some(_) => vec!["--listen", &link_endpoint],
            None => vec![],
        };
        let sim_args: Vec<String> = [
            &["serve", "--mode", "router", "--listen", &hub][..],
            &link_listen,
            &security_args,
            &clock_args,
            &["--task", &task, "--image-size", &size],
        ]
        .concat()
        .iter()
        .map(|s| s.to_string())
        .collect();
        let mut others = vec![ChildProcess::spawn_sibling(
            "sim",
            &sim_args,
            &logs.join("sim.log"),
        )?];
        // Clients cannot open a session before their router listens.
        wait_for_listener(port, START_LIMIT)?;
        for daemon in ["base", "arm"] {
            let mut a = vec!["run".to_string()];
            a.extend(client(
                &[&["--controller", "none"][..], lockstep_flag].concat(),
            ));
            others.push(ChildProcess::spawn_sibling(
                daemon,
                &a,
                &logs.join(format!("{daemon}.log")),
            )?);
        }
        let mut a = vec![
            "run".to_string(),
            "--n-action-steps".to_string(),
            n_action_steps.to_string(),
            "--blend-rows".to_string(),
            args.blend_rows.to_string(),
        ];
        a.extend(client(lockstep_flag));
        others.push(ChildProcess::spawn_sibling(
            "executor",
            &a,
            &logs.join("executor.log"),
        )?);
        let mut a = vec![
            "record".to_string(),
            "--sim-scene".to_string(),
            "--rrd-dir".to_string(),
            args.out.display().to_string(),
        ];
        a.extend(client(lockstep_flag));
        others.push(ChildProcess::spawn_sibling(
            "replay",
            &a,
            &logs.join("recorder.log"),
        )?);
        let delay = args.inject_delay_ms.to_string();
        let mut policy_args: Vec<String> = [
            "serve",
            "--inject-delay-ms",
            &delay,
            "--ckpt",
            &args.ckpt.display().to_string(),
            "--sampler",
            &format!("{:?}", args.sampler).to_lowercase(),
            "--seed",
            &args.scenes.seed.to_string(),
            "--initial",
            &format!("{:?}", args.initial).to_lowercase(),
            "--dtype",
            &args.dtype,
            "--device",
            &args.device,
            "--n-action-steps",
            &n_action_steps.to_string(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        policy_args.extend(client(lockstep_flag));
        // Two hosts: the policy server's `--connect` (the hub's loopback address and port) is, in the
        // laptop's namespace, the delay proxy, which relays across the link to the router.
        if let Some(ns) = &args.policy_netns {
            let proxy: Vec<String> = [
                "bus",
                "delay-proxy",
                "--listen",
                &format!("127.0.0.1:{port}"),
                "--upstream",
                &format!("{}:{port}", crate::split_hosts::ROBOT_ADDRESS),
                "--delay-ms",
                &args.link_delay_ms.to_string(),
                "--jitter-ms",
                &args.link_jitter_ms.to_string(),
            ]
            .iter()
            .map(|s| s.to_string())
            .collect();
            others.push(ChildProcess::spawn_sibling_in(
                Some(ns),
                "stack",
                &proxy,
                &logs.join("link.log"),
            )?);
        }
        let mut processes = Self {
            hub,
            logs: logs.to_path_buf(),
            policy_netns: args.policy_netns.clone(),
            policy_args,
            policy: None,
            others,
            policy_starts: 0,
        };
        processes.start_policy()?;
        Ok((processes, security.apply(SessionConfig::client_of(port))))
    }

    /// An error naming the first process that has exited (they all run for the whole session).
    pub(crate) fn check(&mut self) -> Result<()> {
        let logs = self.logs.clone();
        for child in self.policy.iter_mut().chain(self.others.iter_mut()) {
            if let Some(status) = child.exited() {
                bail!(
                    "{} exited ({status}); its log is in {}",
                    child.name(),
                    logs.display()
                );
            }
        }
        Ok(())
    }

    pub(crate) fn start_policy(&mut self) -> Result<()> {
        let log = self.logs.join(format!("policy.{}.log", self.policy_starts));
        self.policy = Some(ChildProcess::spawn_sibling_in(
            self.policy_netns.as_deref(),
            "policy",
            &self.policy_args,
            &log,
        )?);
        self.policy_starts += 1;
        Ok(())
    }
}

/// Waits until something accepts TCP connections on loopback `port`.
fn wait_for_listener(port: u16, limit: Duration) -> Result<()> {
    let deadline = std::time::Instant::now() + limit;
    let address = std::net::SocketAddr::from(([127, 0, 0, 1], port));
    while std::net::TcpStream::connect_timeout(&address, Duration::from_millis(200)).is_err() {
        if std::time::Instant::now() > deadline {
            bail!("the simulator did not listen on port {port} within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}
