//! `stack estop [--reset]`: the e-stop from a terminal. Engaging is open to every identity; a reset needs an
//! operator's (this command authenticates as `operator` unless `--identity` says otherwise), and after it
//! nothing moves until an operator starts an episode again. The command repeats its message until every
//! holder of the latch (the daemons, an operator station) says it took effect, and prints their answers.

use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use bus::{Node, SessionConfig};
use clap::Args;

/// The identity `stack estop` acts as by default (an operator: it may reset).
pub const ESTOP_NODE: &str = "operator";

/// How long the command tries before it says the robot did not confirm.
const CONFIRM_LIMIT: Duration = Duration::from_secs(10);

#[derive(Args, Debug)]
pub struct EStopArgs {
    /// Reset the e-stop instead of engaging it (operators only; motion resumes after a new START).
    #[arg(long)]
    pub reset: bool,
    /// Why, for the daemons' logs and status.
    #[arg(long, default_value = "stack estop")]
    pub reason: String,
    #[command(flatten)]
    pub session: SessionConfig,
}

pub fn run(args: &EStopArgs) -> Result<()> {
    let node = Node::open_when_up(ESTOP_NODE, &args.session, Duration::from_secs(10))
        .context("joining the robot's bus")?;
    let switch = safety::EStopSwitch::new(&node)?;
    let engage = !args.reset;
    let deadline = Instant::now() + CONFIRM_LIMIT;
    loop {
        switch.press(engage, node.name(), &args.reason)?;
        let holders = safety::estop_holders(&node)?;
        if !holders.is_empty() && holders.iter().all(|(_, s)| s.engaged == engage) {
            let report = serde_json::json!({
                "engaged": engage,
                "holders": holders.iter().map(|(name, _)| name).collect::<Vec<_>>(),
            });
            eprintln!(
                "e-stop {} on {} holder(s)",
                if engage { "engaged" } else { "reset" },
                holders.len()
            );
            println!("{report}");
            return Ok(());
        }
        if Instant::now() > deadline {
            let said: Vec<String> = holders
                .iter()
                .map(|(name, s)| format!("{name}: engaged {}", s.engaged))
                .collect();
            bail!(
                "the e-stop's holders did not confirm within {CONFIRM_LIMIT:?} (answers: {said:?}); {}",
                if holders.is_empty() {
                    "no daemon answered: are they up, and is this the robot's bus?"
                } else {
                    "a reset needs an operator's identity (--identity)"
                }
            );
        }
    }
}
