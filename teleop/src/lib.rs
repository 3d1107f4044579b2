//! The operator station's library: the episode state machine that hands control to one source at a time,
//! the phone's clutch mapping, the phone page's server (HTTPS, pairing token, Origin check), and keyboard
//! teleop.

pub mod clutch;
/// The episode state machine lives in the wire contract (`bus::episode`); re-exported for the station.
pub use bus::episode;
pub mod keys;
pub mod station;
pub mod terminal;
pub mod web;
pub mod web_security;

pub use episode::{EpisodeControl, EpisodeOperator, EpisodeState};
