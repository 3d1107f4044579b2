//! The processes of one evaluation session: the plan `session::evaluation` describes, started, and the
//! bus session the operator joins them by.

use std::path::Path;

use anyhow::{Context, Result};
use bus::session::free_loopback_port;
use bus::SessionConfig;
use policy::config::PolicyConfig;

use crate::eval::EvalArgs;
use crate::launch_security::LaunchSecurity;
use crate::session::Running;

/// After the policy server is lost, how long (simulated) the robot is watched before the episode ends.
pub(crate) const LOST_WATCH_S: f64 = 0.5;

/// Starts the evaluation's processes for the checkpoint's `config` (its execution horizon possibly
/// overridden), logging into `logs`; returns them with the session the operator joins them by.
pub(crate) fn start(
    args: &EvalArgs,
    config: &PolicyConfig,
    logs: &Path,
) -> Result<(Running, SessionConfig)> {
    let security = LaunchSecurity::for_session(&args.security, &args.out)?;
    let port = free_loopback_port().context("finding a free loopback port")?;
    let plan = crate::session::evaluation(args, config, port, security.child_args());
    let running = Running::launch(plan, logs)?;
    Ok((running, security.apply(SessionConfig::client_of(port))))
}
