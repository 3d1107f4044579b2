//! Recording and replay: the recorder of episodes from the bus into rerun recordings and the LeRobot
//! dataset (the `dataset` crate), their review, and a recorded episode played back to the robot.
//!
//! - [`recorder`]: the recorder node, episodes from the bus into `.rrd` files and the dataset;
//! - [`rrd`]: one rerun `.rrd` per episode (cameras, state, actions, paths, events);
//! - [`review`]: a dataset's episodes written as rerun recordings to look at;
//! - [`drive`]: a recorded episode played to the robot over the bus (`replay run --bus`);
//! - [`verify`]: our reader over every episode, and an independent pyarrow check of the layout;
//! - [`bag`]: the robot's topics as a ROS 2 bag in MCAP (`replay bag`);
//! - [`export`]: a dataset's episode as a ROS 2 bag in MCAP, after the fact (`replay export`);
//! - [`figure`]: figures (points, bars) as rerun recordings, for `stack compare`'s plots.

pub mod bag;
pub mod drive;
pub mod export;
pub mod figure;
pub mod recorder;
pub mod review;
pub mod rrd;
pub mod verify;
