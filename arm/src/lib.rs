//! The Kinova Gen3 arm daemon's control code: inverse kinematics on the URDF chain (and, later, the joint-space
//! trajectory generator, the driver trait and the safety layer).

pub mod ik;
pub mod joints;

pub use ik::{IkConfig, IkSolution, IkSolver};
