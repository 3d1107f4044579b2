//! The GStreamer pipeline behind a source: what a camera becomes before we see it.

/// What the policy wants from a camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameFormat {
    pub width: u32,
    pub height: u32,
    /// At most this many frames a second (a faster source is thinned, a slower one never padded).
    pub fps: u32,
}

/// The name of the pipeline's sink, where [`crate::source::CameraSource`] takes the frames.
pub const SINK: &str = "frames";

/// `source` (a GStreamer source description, e.g. `v4l2src device=/dev/video0`), then: any format to RGB,
/// the centre cut to the output's aspect ratio (`aspectratiocrop`), scaled to its size, and thinned to at most
/// its rate without ever repeating a frame (`videorate drop-only`): a stalled camera gives no frames rather
/// than old ones. The sink keeps the newest two and never waits for the clock.
pub fn describe(source: &str, format: FrameFormat) -> String {
    let FrameFormat { width, height, fps } = format;
    format!(
        "{source} ! videoconvert ! aspectratiocrop aspect-ratio={width}/{height} ! videoscale ! \
         videorate drop-only=true max-rate={fps} ! video/x-raw,format=RGB,width={width},height={height} ! \
         appsink name={SINK} max-buffers=2 drop=true sync=false"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_source_is_cropped_scaled_and_thinned_into_the_sink() {
        let d = describe(
            "videotestsrc is-live=true",
            FrameFormat {
                width: 84,
                height: 84,
                fps: 10,
            },
        );
        assert!(d.starts_with("videotestsrc is-live=true ! videoconvert ! "));
        assert!(d.contains("aspectratiocrop aspect-ratio=84/84"));
        assert!(d.contains("videorate drop-only=true max-rate=10"));
        assert!(d.contains("format=RGB,width=84,height=84"));
        assert!(d.ends_with(&format!(
            "appsink name={SINK} max-buffers=2 drop=true sync=false"
        )));
    }
}
