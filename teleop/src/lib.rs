//! The operator station's library: the episode state machine that hands control to one source at a time,
//! the phone's clutch mapping, and the phone page's server.

pub mod clutch;
pub mod episode;
pub mod station;
pub mod web;

pub use episode::{EpisodeControl, EpisodeOperator, EpisodeState};
