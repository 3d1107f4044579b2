//! Decoding a stretch of a video file into RGB frames: `filesrc ! decodebin ! videoconvert ! RGB appsink`,
//! with an accurate seek to the stretch's start, so one episode of a file holding many costs about that
//! episode.

use std::path::Path;
use std::time::Duration;

use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_app::AppSink;

#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    #[error("GStreamer: {0}")]
    Init(String),
    #[error("{path}: {reason}")]
    File { path: String, reason: String },
}

/// One decoded frame: tightly packed RGB rows, top first, and when it is shown: its stream time, in seconds.
/// (That is the buffer's timestamp through its segment: an H.264 file with B-frames has timestamps one
/// reorder delay late and an edit list that takes it back, which the demuxer puts in the segment; FFmpeg,
/// and so LeRobot, count from zero the same way.)
#[derive(Debug, Clone, PartialEq)]
pub struct VideoFrame {
    pub pts_s: f64,
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

const SINK: &str = "frames";
/// Longer than any decoder takes for one frame of a camera-sized video: no frame this long is a stall.
const FRAME_TIMEOUT: Duration = Duration::from_secs(10);

/// The frames of `path` shown from `from_s` up to, not including, `to_s`, each `size` (width, height): a
/// frame of another size is an error at once, before a file claiming huge frames can fill the memory.
pub fn decode_segment(
    path: &Path,
    from_s: f64,
    to_s: f64,
    size: (u32, u32),
) -> Result<Vec<VideoFrame>, VideoError> {
    let failed = |reason: String| VideoError::File {
        path: path.display().to_string(),
        reason,
    };
    if !path.is_file() {
        return Err(failed("no such file".into()));
    }
    if !(from_s.is_finite() && to_s.is_finite() && 0.0 <= from_s && from_s <= to_s) {
        return Err(failed(format!("no stretch {from_s}..{to_s} s")));
    }
    gst::init().map_err(|e| VideoError::Init(e.to_string()))?;
    let pipeline = gst::parse::launch(&format!(
        "filesrc name=file ! decodebin ! videoconvert ! video/x-raw,format=RGB ! \
         appsink name={SINK} sync=false max-buffers=4"
    ))
    .map_err(|e| failed(e.to_string()))?
    .downcast::<gst::Pipeline>()
    .map_err(|_| failed("not a pipeline".into()))?;
    let running = Running(pipeline.clone());
    let file = pipeline
        .by_name("file")
        .expect("the pipeline names its filesrc");
    file.set_property("location", path.to_string_lossy().as_ref());
    let sink = pipeline
        .by_name(SINK)
        .and_then(|e| e.downcast::<AppSink>().ok())
        .expect("the pipeline names its appsink");

    // Prerolled (paused with a first frame decoded), the pipeline can seek.
    pipeline
        .set_state(gst::State::Paused)
        .map_err(|_| failed(bus_error(&pipeline).unwrap_or("does not open".into())))?;
    let (changed, _, _) = pipeline.state(gst::ClockTime::from_seconds(10));
    if changed.is_err() {
        return Err(failed(
            bus_error(&pipeline).unwrap_or("not a video GStreamer can decode".into()),
        ));
    }
    if from_s > 0.0 {
        // Seek positions are stream times, as the frames' are.
        let start = gst::ClockTime::from_nseconds((from_s * 1e9).round() as u64);
        pipeline
            .seek_simple(gst::SeekFlags::FLUSH | gst::SeekFlags::ACCURATE, start)
            .map_err(|e| failed(format!("cannot seek to {from_s} s: {e}")))?;
    }
    pipeline
        .set_state(gst::State::Playing)
        .map_err(|_| failed(bus_error(&pipeline).unwrap_or("does not play".into())))?;

    let mut frames = Vec::new();
    // Frames within half a microsecond of the ends count as at them (stamps are rounded to the timescale).
    let (from, to) = (from_s - 5e-7, to_s - 5e-7);
    loop {
        let Some(sample) = sink.try_pull_sample(gst::ClockTime::from_nseconds(
            FRAME_TIMEOUT.as_nanos() as u64,
        )) else {
            if sink.is_eos() {
                break;
            }
            return Err(failed(
                bus_error(&pipeline).unwrap_or("no frame within 10 s".into()),
            ));
        };
        let frame = rgb_frame(&sample, size).map_err(failed)?;
        if frame.pts_s >= to {
            break;
        }
        if frame.pts_s >= from {
            frames.push(frame);
        }
    }
    drop(running);
    Ok(frames)
}

/// Sets the pipeline to NULL however the decoding ends (GStreamer's threads stop with it).
struct Running(gst::Pipeline);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.set_state(gst::State::Null);
    }
}

fn rgb_frame(sample: &gst::Sample, size: (u32, u32)) -> Result<VideoFrame, String> {
    let caps = sample.caps().ok_or("a frame without caps")?;
    let s = caps.structure(0).ok_or("a frame without caps")?;
    let (width, height) = (
        s.get::<i32>("width").map_err(|e| e.to_string())? as u32,
        s.get::<i32>("height").map_err(|e| e.to_string())? as u32,
    );
    if (width, height) != size {
        return Err(format!(
            "frames of {width}x{height}, expected {}x{}",
            size.0, size.1
        ));
    }
    let buffer = sample.buffer().ok_or("a sample without a buffer")?;
    let pts = buffer.pts().ok_or("a frame without a presentation time")?;
    let stream_time = sample
        .segment()
        .and_then(|segment| segment.downcast_ref::<gst::ClockTime>())
        .and_then(|segment| segment.to_stream_time(pts))
        .ok_or("a frame outside its segment")?;
    let pts_s = stream_time.nseconds() as f64 / 1e9;
    let map = buffer.map_readable().map_err(|e| e.to_string())?;
    let bytes = map.as_slice();
    let row = width as usize * 3;
    // GStreamer pads RGB rows to four bytes.
    let stride = row.div_ceil(4) * 4;
    let rgb = if bytes.len() == row * height as usize {
        bytes.to_vec()
    } else if bytes.len() == stride * height as usize {
        bytes
            .chunks(stride)
            .flat_map(|r| &r[..row])
            .copied()
            .collect()
    } else {
        return Err(format!(
            "a frame of {} bytes is not {width}x{height} RGB",
            bytes.len()
        ));
    };
    Ok(VideoFrame {
        pts_s,
        width,
        height,
        rgb,
    })
}

/// The first error the pipeline posted, if any.
fn bus_error(pipeline: &gst::Pipeline) -> Option<String> {
    let bus = pipeline.bus()?;
    while let Some(message) = bus.pop_filtered(&[gst::MessageType::Error]) {
        if let gst::MessageView::Error(e) = message.view() {
            return Some(e.error().to_string());
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three seconds of a test pattern at 10 fps, 84x84, encoded with `encoder` into an mp4.
    fn encode_test_video(path: &Path, encoder: &str) {
        gst::init().unwrap();
        let pipeline = gst::parse::launch(&format!(
            "videotestsrc num-buffers=30 pattern=smpte ! \
             video/x-raw,width=84,height=84,framerate=10/1 ! videoconvert ! {encoder} ! mp4mux ! \
             filesink location={}",
            path.display()
        ))
        .unwrap();
        pipeline.set_state(gst::State::Playing).unwrap();
        let bus = pipeline.bus().unwrap();
        let done = bus
            .timed_pop_filtered(
                gst::ClockTime::from_seconds(60),
                &[gst::MessageType::Eos, gst::MessageType::Error],
            )
            .unwrap();
        assert!(matches!(done.view(), gst::MessageView::Eos(_)), "{done:?}");
        pipeline.set_state(gst::State::Null).unwrap();
    }

    const SIZE: (u32, u32) = (84, 84);

    #[test]
    fn a_stretch_of_an_av1_or_h264_file_decodes_to_its_frames() {
        let dir = tempfile::tempdir().unwrap();
        for (name, encoder) in [
            ("av1.mp4", "av1enc cpu-used=8 ! av1parse"),
            ("h264.mp4", "openh264enc ! h264parse"),
        ] {
            let path = dir.path().join(name);
            encode_test_video(&path, encoder);
            let all = decode_segment(&path, 0.0, 3.0, SIZE).unwrap();
            assert_eq!(all.len(), 30, "{name}");
            let middle = decode_segment(&path, 1.0, 2.0, SIZE).unwrap();
            let stamps: Vec<f64> = middle.iter().map(|f| f.pts_s).collect();
            assert_eq!(middle.len(), 10, "{name}: {stamps:?}");
            for (k, frame) in middle.iter().enumerate() {
                assert!(
                    (frame.pts_s - (1.0 + k as f64 * 0.1)).abs() < 1e-3,
                    "{stamps:?}"
                );
                assert_eq!(
                    (frame.width, frame.height, frame.rgb.len()),
                    (84, 84, 84 * 84 * 3)
                );
                // The seek lands on the frame itself, not the keyframe before it.
                assert_eq!(frame.rgb, all[10 + k].rgb, "{name}: frame {k}");
            }
            let wrong = decode_segment(&path, 0.0, 3.0, (640, 480)).unwrap_err();
            assert!(
                wrong.to_string().contains("84x84, expected 640x480"),
                "{wrong}"
            );
        }
    }

    #[test]
    fn a_missing_or_broken_file_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let missing = decode_segment(&dir.path().join("none.mp4"), 0.0, 1.0, SIZE).unwrap_err();
        assert!(missing.to_string().contains("no such file"), "{missing}");
        let junk = dir.path().join("junk.mp4");
        std::fs::write(&junk, b"not a video at all").unwrap();
        let broken = decode_segment(&junk, 0.0, 1.0, SIZE).unwrap_err();
        assert!(broken.to_string().contains("junk.mp4"), "{broken}");
        let backwards = decode_segment(&junk, 2.0, 1.0, SIZE).unwrap_err();
        assert!(backwards.to_string().contains("no stretch"), "{backwards}");
    }
}
