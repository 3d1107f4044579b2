//! `dataset`: demonstrations in the LeRobot v3 layout, for the recorder
//! that writes them and the trainer that reads them. Neither the simulator nor rerun: the laptop's policy
//! builds on this crate and `bus` alone.
//!
//! - [`layout`]: paths, feature names and `meta/info.json`;
//! - [`writer`]: appends whole episodes atomically (a crash never corrupts earlier ones);
//! - [`commit`]: the append's commit point, `meta/` swapped whole, and what a crash leaves cleared;
//! - [`reader`]: opens a dataset, reconciles a partly written last episode away, loads episodes;
//! - [`stats`]: `meta/stats.json`, merged episode by episode; [`episode_stats`]: each episode's own, in
//!   `meta/episodes` as LeRobot keeps them;
//! - [`windows`]: the training windows (observation pairs and 16-action chunks);
//! - [`image`]: the cameras' 8-bit RGB images and their PNG encoding;
//! - [`videos`]: cameras stored as video (LeRobot's default), decoded per episode.

mod columns;
pub mod commit;
pub mod episode_stats;
pub mod image;
pub mod layout;
mod parquet_file;
pub mod reader;
pub mod stats;
mod tables;
mod tasks;
pub mod videos;
pub mod windows;
pub mod writer;

pub use image::{RgbImage, StoredImage};
pub use reader::Dataset;
pub use writer::{DatasetWriter, Episode, Frame};
