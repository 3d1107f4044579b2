//! The operator station's library: the episode state machine that hands control to one source at a time.

pub mod episode;

pub use episode::{EpisodeControl, EpisodeOperator, EpisodeState};
