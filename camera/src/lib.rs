//! The robot's cameras through GStreamer: any source pipeline (`v4l2src` for the base's USB camera,
//! `rtspsrc location=rtsp://...` for the Gen3's wrist camera, files, `videotestsrc`) centre-cropped to the
//! policy's aspect ratio, scaled to its size, and handed over as RGB frames stamped with their capture time
//! ([`source`]); `camera run` publishes them as `sensor_msgs/Image` and says on its status when the source
//! stalls and when it is back ([`watch`]).

pub mod pipeline;
pub mod source;
pub mod watch;
