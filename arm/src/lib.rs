//! The Kinova Gen3 arm daemon: inverse kinematics on the URDF chain ([`ik`]), joint limits ([`joints`]), the
//! hardware boundary ([`driver`]; ros2_control's in [`ros2_driver`]), command checks and the joint-space trajectory ([`controller`]), how it stopped ([`stop_meter`]), and the loop
//! that ties them to the bus and the safety layer ([`daemon`]).

pub mod controller;
pub mod daemon;
pub mod driver;
pub mod ik;
pub mod joints;
pub mod ros2_driver;
pub mod stop_meter;

pub use ik::{IkConfig, IkSolution, IkSolver};
