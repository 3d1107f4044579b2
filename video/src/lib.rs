//! Camera streams stored as video: LeRobot keeps each camera of a dataset as mp4 files (AV1 by default,
//! H.264 too), several episodes one after another in a file. [`decode_segment`] gives the frames of one
//! stretch of a file as RGB, each with its presentation time.

mod decode;

pub use decode::{decode_segment, VideoError, VideoFrame};
