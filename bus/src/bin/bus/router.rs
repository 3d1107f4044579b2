//! `bus router`: the robot's hub on hardware. In simulation `sim serve --mode router` is the hub; on a
//! robot nothing simulates, so this process is the router every daemon, driver, camera and laptop joins. It
//! enforces the access control of the robot's PKI (mutual TLS, one role per identity: `bus::acl`), reports
//! what that refused (`bus::refusals`), and says on `<robot>/status/router` which identities are connected
//! (`bus::hub`), whenever that changes and every `--status-every-s`: both from one read of its metrics by
//! the node's report.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use bus::session::Mode;
use bus::{Node, SessionConfig};
use clap::Args;

/// The router's node name, and its identity in the robot's PKI.
pub const ROUTER_NODE: &str = "router";

#[derive(Args)]
pub struct RouterArgs {
    #[command(flatten)]
    pub session: SessionConfig,
    /// Report the connected sessions at least this often (s), besides each change.
    #[arg(long, default_value_t = 5.0)]
    status_every_s: f64,
    /// Exit after this long (s); 0: until SIGINT or SIGTERM.
    #[arg(long, default_value_t = 0.0)]
    max_seconds: f64,
}

pub fn serve(args: RouterArgs) -> Result<()> {
    if args.session.mode.is_some_and(|m| m != Mode::Router) {
        bail!("`bus router` is the robot's router: leave out --mode (or say --mode router)");
    }
    if args.session.listen.is_empty() && args.session.config_file.is_none() {
        bail!(
            "say where the robot's processes reach the router: --listen tcp/ADDRESS:PORT (repeatable; \
             e.g. the robot's LAN address for the laptop and tcp/127.0.0.1:7447 for its own processes)"
        );
    }
    if !(args.status_every_s.is_finite() && args.status_every_s > 0.0) {
        bail!("--status-every-s must be a positive number of seconds");
    }
    let session = SessionConfig {
        mode: Some(Mode::Router),
        ..args.session
    };
    let every = Duration::from_secs_f64(args.status_every_s);
    let node = Node::open(ROUTER_NODE, &session)?.report_connected(every)?;
    let _alive = node.declare_alive()?;
    let stop = bus::shutdown::on_terminate()?;
    tracing::info!(
        "routing for robot {} on {}",
        node.keys().robot(),
        session.listen.join(", ")
    );
    let started = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if args.max_seconds > 0.0 && started.elapsed().as_secs_f64() >= args.max_seconds {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Ok(())
}
