//! `executor`: plays the policy's action chunks on the robot clock (`docs/spec/stack.md` section 4).

use std::sync::atomic::AtomicBool;

use anyhow::Result;
use clap::{Parser, Subcommand};
use executor::node::{Executor, ExecutorConfig, NODE_NAME};

#[derive(Parser)]
#[command(
    name = "executor",
    about = "Chunk executor: policy chunks -> base and arm commands"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// <robot>/policy/chunk in; <robot>/base/cmd, <robot>/arm/cmd and <robot>/status/executor out.
    Run {
        #[command(flatten)]
        session: bus::SessionConfig,
        /// Rows of a chunk played before the next chunk is expected (the rest is a reserve); at least 1.
        #[arg(long, default_value_t = 8, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
        n_action_steps: usize,
        /// Policy period (s).
        #[arg(long, default_value_t = bus::layout::POLICY_DT)]
        dt: f64,
        /// Follow `sim serve --clock sim --lockstep executor,...` tick by tick instead of the wall clock.
        #[arg(long)]
        lockstep: bool,
        /// Rows of each new chunk blended with the rows of the chunk it replaces, the new one's weight
        /// rising linearly (LeRobot-style blending at chunk boundaries); 0 switches plainly.
        #[arg(long, default_value_t = 0)]
        blend_rows: usize,
    },
}

fn main() -> Result<()> {
    bus::logging::init();
    match Cli::parse().command {
        Command::Run {
            session,
            n_action_steps,
            dt,
            lockstep,
            blend_rows,
        } => {
            anyhow::ensure!(dt > 0.0 && dt <= 1.0, "--dt must be in (0, 1] s");
            let node = bus::Node::open(NODE_NAME, &session)?;
            let config = ExecutorConfig {
                n_action_steps,
                dt,
                lockstep,
                blend_rows,
                ..ExecutorConfig::default()
            };
            let mut executor = Executor::new(node, config)?;
            let stop = AtomicBool::new(false);
            if lockstep {
                executor.run_lockstep(&stop)
            } else {
                executor.run(&stop)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_rows_per_chunk_is_refused_rather_than_played_as_one() {
        let parse = |rows: &str| Cli::try_parse_from(["executor", "run", "--n-action-steps", rows]);
        assert!(parse("0").is_err());
        let Command::Run { n_action_steps, .. } = parse("1").unwrap().command;
        assert_eq!(n_action_steps, 1);
    }
}
