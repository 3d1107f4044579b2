//! The safety layer shared by the base and arm daemons (docs/spec/stack.md section 5). Each piece has one job:
//!
//! - [`Authority`]: who is in control (from `<robot>/episode/event`), whether they are alive, and how many
//!   commands from anyone else were ignored;
//! - [`EStopLatch`]: `<robot>/estop`, latched until an explicit reset on `<robot>/estop/reset`, optionally
//!   kept on disk too ([`EStopRecord`]);
//! - [`Watchdog`]: how long since the last accepted command;
//! - [`StatusReporter`]: why something was refused, on `<robot>/status/<node>`, rate-limited per reason;
//! - [`Guard`]: all of them, as the two questions a daemon asks each step (admit this command? stop now?).
//!
//! Times are on the node's clock (the wall clock, or the simulator's), so the same code runs lock-stepped.

mod authority;
mod estop;
mod estop_record;
mod guard;
pub mod limit_arg;
mod status;
mod watchdog;

pub use authority::Authority;
pub use estop::{holders as estop_holders, EStopLatch, EStopSwitch};
pub use estop_record::EStopRecord;
pub use guard::{Guard, Stop};
pub use status::StatusReporter;
pub use watchdog::Watchdog;

/// The watchdog period of docs/spec/stack.md: 2.5 policy periods.
pub const COMMAND_TIMEOUT_S: f64 = 0.25;

/// The oldest a command may be, on the robot's clock, when a daemon takes it (s). Commands held up by a
/// network partition arrive together once it heals; applying them would replay motion the controller asked
/// for long ago. Two watchdog periods: by then the daemon has stopped for want of them, and the controller's
/// next fresh command resumes.
pub const MAX_COMMAND_AGE_S: f64 = 2.0 * COMMAND_TIMEOUT_S;
