//! `stack eval --clock real --split-hosts`: the laptop and the robot as two hosts. The run makes two
//! network namespaces joined by a veth pair (`robot` 10.231.0.1, `laptop` 10.231.0.2, addresses that exist
//! only inside them), runs itself again inside the robot's namespace (simulator, daemons, executor,
//! recorder, operator), and that inner run starts the policy server inside the laptop's namespace, where it
//! reaches the robot's router only across the veth link, through a delay proxy (`bus delay-proxy`)
//! that adds `--link-delay-ms` (and `--link-jitter-ms`) each way. The namespaces are removed when the run
//! ends. Needs root (`ip netns`); refused with a clear error otherwise. `stack compare --split-hosts` runs
//! all its evaluations inside the same two hosts.

use std::process::{Command, Stdio};

use anyhow::{bail, Context, Result};
use clap::Args;
use serde::{Deserialize, Serialize};

/// The injected delay of a two-host run's link.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinkDelay {
    pub delay_ms: f64,
    pub jitter_ms: f64,
}

/// Where the policy server runs: on this host (the default) or on a "laptop" of its own behind a link.
#[derive(Args, Debug, Clone, Default, PartialEq)]
pub struct TwoHostsArgs {
    /// The laptop and the robot as two hosts: the policy server in its own network namespace, across a
    /// veth link with `--link-delay-ms` each way. Needs root; with `--clock real`.
    #[arg(long)]
    pub split_hosts: bool,
    /// One-way delay of the laptop <-> robot link (ms), with `--split-hosts`.
    #[arg(long, default_value_t = 0.0)]
    pub link_delay_ms: f64,
    /// Extra one-way delay, uniform in [0, J] (ms), with `--split-hosts`.
    #[arg(long, default_value_t = 0.0)]
    pub link_jitter_ms: f64,
    /// Set by `--split-hosts` for the run inside the robot's namespace: the laptop's namespace.
    #[arg(long, hide = true)]
    pub policy_netns: Option<String>,
}

impl TwoHostsArgs {
    /// Whether this is the outer run, which must make the namespaces and run itself again inside.
    pub fn outer(&self) -> bool {
        self.split_hosts && self.policy_netns.is_none()
    }

    /// The link's injected delay, inside a two-host run.
    pub fn link(&self) -> Option<LinkDelay> {
        self.policy_netns.as_ref().map(|_| LinkDelay {
            delay_ms: self.link_delay_ms,
            jitter_ms: self.link_jitter_ms,
        })
    }
}

/// The robot's address on the link (the laptop's is `.2`), inside the namespaces only.
pub const ROBOT_ADDRESS: &str = "10.231.0.1";
const LAPTOP_ADDRESS: &str = "10.231.0.2";
const PREFIX: &str = "/30";

/// Runs `ip` with `args`; an error with its output if it fails.
fn ip(args: &[&str]) -> Result<()> {
    let out = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .context("running `ip` (iproute2)")?;
    if !out.status.success() {
        bail!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(())
}

/// Two namespaces and the veth link between them, removed when dropped.
pub struct TwoHosts {
    pub robot: String,
    pub laptop: String,
}

impl TwoHosts {
    pub fn create() -> Result<Self> {
        let id = std::process::id();
        let hosts = Self {
            robot: format!("tb-robot-{id}"),
            laptop: format!("tb-laptop-{id}"),
        };
        ip(&["netns", "add", &hosts.robot])
            .context("--split-hosts makes network namespaces (`ip netns add`), which needs root")?;
        ip(&["netns", "add", &hosts.laptop])?;
        // Interface names are at most 15 bytes.
        let (robot_if, laptop_if) = (format!("tbr{id}"), format!("tbl{id}"));
        ip(&[
            "link", "add", &robot_if, "type", "veth", "peer", "name", &laptop_if,
        ])?;
        for (ns, dev, address) in [
            (&hosts.robot, &robot_if, ROBOT_ADDRESS),
            (&hosts.laptop, &laptop_if, LAPTOP_ADDRESS),
        ] {
            ip(&["link", "set", dev, "netns", ns])?;
            ip(&[
                "-n",
                ns,
                "addr",
                "add",
                &format!("{address}{PREFIX}"),
                "dev",
                dev,
            ])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(hosts)
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        // Removing a namespace removes its end of the veth pair, and with it the other end.
        for ns in [&self.robot, &self.laptop] {
            if let Err(e) = ip(&["netns", "del", ns]) {
                eprintln!("warning: {e}");
            }
        }
    }
}

/// The outer run of `--split-hosts` (which must be on the wall clock): this command again inside the two
/// hosts, exiting with its status.
pub fn run_outer(on_the_wall_clock: bool) -> Result<()> {
    anyhow::ensure!(
        on_the_wall_clock,
        "--split-hosts needs --clock real (a robot's link does not lock-step)"
    );
    let status = run()?;
    std::process::exit(status.code().unwrap_or(1));
}

/// Makes the two hosts and runs this command (an evaluation or a comparison) again inside the robot's, the
/// policy server placed in the laptop's; its output is this run's. Returns its exit status.
pub fn run() -> Result<std::process::ExitStatus> {
    let hosts = TwoHosts::create()?;
    let exe = std::env::current_exe().context("locating the stack executable")?;
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--split-hosts")
        .collect();
    let status = Command::new("ip")
        .args(["netns", "exec", &hosts.robot])
        .arg(&exe)
        .args(&args)
        .args(["--policy-netns", &hosts.laptop])
        .status()
        .context("running the evaluation inside the robot's namespace")?;
    drop(hosts);
    Ok(status)
}
