//! A session of the stack as data: the processes it runs (binary, arguments, name on the bus, lock-step
//! membership, network namespace) in one [`SessionPlan`], so `stack up`, `stack eval` and the tests start
//! the same processes from one description; and the running session, whose processes stop with it.

mod child;
mod named;
pub mod nodes;
mod plan;
mod running;

pub use named::{evaluation, robot, RobotOptions, EVAL_NODE};
pub use plan::SessionPlan;
pub use running::Running;

/// How long a node may take to come up (the policy server loads its checkpoint first).
pub const START_LIMIT: std::time::Duration = std::time::Duration::from_secs(120);

#[cfg(test)]
mod tests;
