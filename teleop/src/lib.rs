//! The operator station's library: the episode state machine that hands control to one source at a time,
//! the phone's clutch mapping, the phone page's server, and keyboard teleop.

pub mod clutch;
pub mod episode;
pub mod keys;
pub mod station;
pub mod terminal;
pub mod web;

pub use episode::{EpisodeControl, EpisodeOperator, EpisodeState};
