//! The simulator: the TidyBot++-class robot in a small world, standing in for the hardware.
//!
//! - [`scene`]: what a seed and a task put where (table, cube, bin, the robot's start).
//! - [`robot`]: the robot's joints, base and gripper, moved by low-level commands under their limits.
//! - [`physics`]: the objects (rapier3d rigid bodies) and grasping.
//! - [`world`]: all of it stepped together at a fixed physics step; cameras; task judging.
//! - [`render`]: a small CPU rasteriser for the base and wrist cameras.
//! - [`expert`]: the scripted expert that drives the robot through teleop-level commands.
//! - [`disturbance`]: seeded pushes of the executed commands, for demonstrations that show recoveries.
//! - [`stack`]: the in-process stand-in for the daemons that turns those commands into low-level ones.

pub mod body;
pub mod digest;
pub mod disturbance;
pub mod episode;
pub mod expert;
pub mod math;
pub mod physics;
pub mod render;
pub mod robot;
pub mod scene;
pub mod server;
pub mod sheet;
pub mod stack;
pub mod task;
pub mod world;

pub use scene::{SceneSpec, Task};
pub use world::World;
