//! One running GStreamer pipeline and the frames it gives, each stamped with when it was captured.

use std::time::Duration;

use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_app::AppSink;

use crate::pipeline::{describe, FrameFormat, SINK};

#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("GStreamer: {0}")]
    Init(String),
    #[error("the pipeline `{pipeline}` does not build: {reason}")]
    Pipeline { pipeline: String, reason: String },
    #[error("the source failed: {0}")]
    Failed(String),
    #[error("the source ended")]
    Ended,
}

/// One frame: tightly packed RGB rows, top first.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
    /// How long before it was handed over it was captured (from GStreamer's capture timestamp).
    pub age: Duration,
}

pub struct CameraSource {
    pipeline: gst::Pipeline,
    sink: AppSink,
    format: FrameFormat,
}

impl CameraSource {
    /// Builds and starts the pipeline of `source`.
    pub fn start(source: &str, format: FrameFormat) -> Result<Self, SourceError> {
        gst::init().map_err(|e| SourceError::Init(e.to_string()))?;
        let description = describe(source, format);
        let broken = |reason: String| SourceError::Pipeline {
            pipeline: description.clone(),
            reason,
        };
        let pipeline = gst::parse::launch(&description)
            .map_err(|e| broken(e.to_string()))?
            .downcast::<gst::Pipeline>()
            .map_err(|_| broken("not a pipeline".into()))?;
        let sink = pipeline
            .by_name(SINK)
            .and_then(|e| e.downcast::<AppSink>().ok())
            .ok_or_else(|| broken("no appsink".into()))?;
        pipeline
            .set_state(gst::State::Playing)
            .map_err(|e| broken(e.to_string()))?;
        Ok(Self {
            pipeline,
            sink,
            format,
        })
    }

    /// The next frame within `timeout`; `Ok(None)` if none came (a stalled or slow source), an error if the
    /// pipeline failed or ended.
    pub fn next_frame(&self, timeout: Duration) -> Result<Option<Frame>, SourceError> {
        self.check_bus()?;
        let Some(sample) = self
            .sink
            .try_pull_sample(gst::ClockTime::from_nseconds(timeout.as_nanos() as u64))
        else {
            return self.check_bus().map(|()| None);
        };
        let Some(buffer) = sample.buffer() else {
            return Ok(None);
        };
        let map = buffer
            .map_readable()
            .map_err(|e| SourceError::Failed(e.to_string()))?;
        let (width, height) = (self.format.width, self.format.height);
        let rgb = map.as_slice();
        if rgb.len() != (width * height * 3) as usize {
            return Err(SourceError::Failed(format!(
                "a frame of {} bytes, not {width}x{height} RGB",
                rgb.len()
            )));
        }
        Ok(Some(Frame {
            width,
            height,
            rgb: rgb.to_vec(),
            age: self.age(buffer.pts()),
        }))
    }

    /// How long ago a buffer with timestamp `pts` was captured: the pipeline clock now, less the time the
    /// pipeline started and the buffer's running time. Zero where that cannot be read or makes no sense (a
    /// file played as fast as it decodes has no capture time).
    fn age(&self, pts: Option<gst::ClockTime>) -> Duration {
        let (Some(pts), Some(clock), Some(base)) =
            (pts, self.pipeline.clock(), self.pipeline.base_time())
        else {
            return Duration::ZERO;
        };
        let now = clock.time();
        let age = now.nseconds() as i128 - base.nseconds() as i128 - pts.nseconds() as i128;
        if (0..1_000_000_000).contains(&age) {
            Duration::from_nanos(age as u64)
        } else {
            Duration::ZERO
        }
    }

    /// An error or the end of the stream, if the pipeline said so.
    fn check_bus(&self) -> Result<(), SourceError> {
        let Some(bus) = self.pipeline.bus() else {
            return Ok(());
        };
        while let Some(message) =
            bus.pop_filtered(&[gst::MessageType::Error, gst::MessageType::Eos])
        {
            match message.view() {
                gst::MessageView::Error(e) => {
                    return Err(SourceError::Failed(format!(
                        "{} ({})",
                        e.error(),
                        e.debug().map(|d| d.to_string()).unwrap_or_default()
                    )))
                }
                gst::MessageView::Eos(_) => return Err(SourceError::Ended),
                _ => {}
            }
        }
        Ok(())
    }
}

impl Drop for CameraSource {
    fn drop(&mut self) {
        let _ = self.pipeline.set_state(gst::State::Null);
    }
}
