//! `stack eval --clock real --split-hosts`: the laptop and the robot as two hosts. The run makes two
//! network namespaces joined by a veth pair (`robot` 10.231.0.1, `laptop` 10.231.0.2, addresses that exist
//! only inside them), runs itself again inside the robot's namespace (simulator, daemons, executor,
//! recorder, operator), and that inner run starts the policy server inside the laptop's namespace, where it
//! reaches the robot's router only across the veth link, through a delay proxy (`bus delay-proxy`)
//! that adds `--link-delay-ms` (and `--link-jitter-ms`) each way. The namespaces are removed when the run
//! ends. Needs root (`ip netns`); refused with a clear error otherwise.

use std::process::{Command, Stdio};

use anyhow::{bail, Context, Result};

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

/// Makes the two hosts and runs this evaluation again inside the robot's, the policy server placed in the
/// laptop's; its output is this run's. Returns its exit status.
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
