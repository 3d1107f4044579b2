//! Recording and replay: the demonstration dataset in the LeRobot v3 layout and the per-episode rerun
//! recordings (stack.md section 6).
//!
//! - [`layout`]: paths, feature names and `meta/info.json`;
//! - [`writer`]: appends whole episodes atomically (a crash never corrupts earlier ones);
//! - [`reader`]: opens a dataset, reconciles a partly written last episode away, loads episodes;
//! - [`recorder`]: the recorder node, episodes from the bus into `.rrd` files and the dataset;
//! - [`rrd`]: one rerun `.rrd` per episode (cameras, state, actions, paths, events);
//! - [`stats`]: `meta/stats.json`, merged episode by episode;
//! - [`windows`]: the training windows of policy.md section 6.4 (observation pairs and 16-action chunks);
//! - [`drive`]: a recorded episode played to the robot over the bus (`replay run --bus`);
//! - [`verify`]: our reader over every episode, and an independent pyarrow check of the layout.

pub mod drive;
mod files;
pub mod layout;
pub mod reader;
pub mod recorder;
pub mod review;
pub mod rrd;
pub mod stats;
mod tables;
pub mod verify;
pub mod windows;
pub mod writer;

pub use reader::Dataset;
pub use writer::{DatasetWriter, Episode, Frame, RgbImage};
