//! `base`: the holonomic base daemon. `base run` commands the base through its driver (today: the simulator's,
//! over `<robot>/hw/base/...`).

use std::sync::atomic::AtomicBool;

use anyhow::Result;
use base::controller::BaseConfig;
use base::daemon::NODE_NAME;
use base::{BaseDaemon, SimBaseDriver};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "base", about = "Holonomic base daemon (TidyBot++ class)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Runs the daemon: <robot>/base/cmd in, <robot>/base/state out, the driver below.
    Run {
        #[command(flatten)]
        session: bus::SessionConfig,
        /// Who is in control until an episode event hands control over (`none`: nobody).
        #[arg(long, default_value = "none")]
        controller: String,
        /// Pose targets must lie within this radius of the odometry origin (m).
        #[arg(long, default_value_t = 5.0, value_parser = safety::limit_arg::positive_finite)]
        workspace_radius_m: f64,
        /// Pose targets farther than this from the base are refused (m).
        #[arg(long, default_value_t = 3.0, value_parser = safety::limit_arg::positive_finite)]
        max_step_m: f64,
        /// Control period (s); the loop runs once per driver report, which should come at this rate.
        #[arg(long, default_value_t = 0.01, value_parser = safety::limit_arg::positive_finite)]
        dt: f64,
        /// Lock-stepped with `sim serve --clock sim --lockstep ...`: a command takes effect at the first
        /// driver report stamped after it, so results do not depend on message timing.
        #[arg(long)]
        lockstep: bool,
        /// Keep the e-stop latch in this file too, so it outlives a restart of every process of the robot at
        /// once (read at start, written at each engage and reset; unreadable counts as engaged).
        #[arg(long, value_name = "FILE")]
        estop_file: Option<std::path::PathBuf>,
    },
}

fn main() -> Result<()> {
    bus::logging::init();
    match Cli::parse().command {
        Command::Run {
            session,
            controller,
            workspace_radius_m,
            max_step_m,
            dt,
            lockstep,
            estop_file,
        } => {
            anyhow::ensure!(dt > 0.0 && dt <= 0.1, "--dt must be in (0, 0.1] s");
            let node = bus::Node::open(NODE_NAME, &session)?;
            let driver = SimBaseDriver::new(&node)?;
            let config = BaseConfig {
                workspace_radius_m,
                max_step_m,
                dt,
                lockstep,
                estop_file,
                ..BaseConfig::default()
            };
            let mut daemon = BaseDaemon::new(node, driver, config, &controller)?;
            daemon.run(&AtomicBool::new(false));
            Ok(())
        }
    }
}
