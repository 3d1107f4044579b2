//! The base daemon: the one process that commands the holonomic base's motors.
//!
//! - [`driver`]: the hardware boundary (a trait; the simulator's driver speaks `<robot>/hw/base/...`);
//! - [`controller`]: command checks, odometry frame, trajectory and braking, free of any I/O;
//! - [`daemon`]: the loop that ties driver, bus, safety and controller together, one step per driver feedback.

pub mod controller;
pub mod daemon;
pub mod driver;

pub use controller::{BaseConfig, BaseController};
pub use daemon::BaseDaemon;
pub use driver::{BaseDriver, BaseFeedback, SimBaseDriver};
