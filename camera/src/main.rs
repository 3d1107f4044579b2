//! `camera run`: one camera's GStreamer pipeline to `<robot>/camera/<camera>/image`.

use std::time::{Duration, Instant};

use anyhow::Result;
use bus::msg::diagnostic_msgs::KeyValue;
use bus::msg::sensor_msgs::Image;
use bus::msg::tidybot_msgs::Status;
use bus::msg::Header;
use bus::{Camera, Qos, Time};
use camera::pipeline::FrameFormat;
use camera::source::CameraSource;
use camera::watch::{Change, Watch};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "camera",
    about = "A camera of the robot through GStreamer, on the bus"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args)]
struct RunArgs {
    #[command(flatten)]
    session: bus::SessionConfig,
    /// Which camera this is (its topic, and its identity `camera_<camera>`).
    #[arg(long, value_enum)]
    camera: Camera,
    /// The GStreamer source, e.g. `v4l2src device=/dev/video0`, `rtspsrc location=rtsp://192.168.1.10/color
    /// latency=0 ! decodebin`, `videotestsrc is-live=true`.
    #[arg(long, value_name = "PIPELINE")]
    source: String,
    /// The policy's image size (the source's centre is cut to this aspect ratio, then scaled).
    #[arg(long, default_value_t = 84)]
    width: u32,
    #[arg(long, default_value_t = 84)]
    height: u32,
    /// At most this many frames a second.
    #[arg(long, default_value_t = 10)]
    fps: u32,
    /// Nothing for this long is a stall: said on status, and the pipeline is restarted until frames come.
    #[arg(long, default_value_t = 0.5, value_parser = safety::limit_arg::positive_finite)]
    stall_s: f64,
    /// Stop after this long (s); run until stopped if absent.
    #[arg(long, value_parser = safety::limit_arg::positive_finite)]
    max_wall_s: Option<f64>,
}

#[derive(Subcommand)]
enum Command {
    /// Publishes the camera's frames as sensor_msgs/Image (rgb8, the capture time as stamp).
    Run(Box<RunArgs>),
}

fn main() -> Result<()> {
    let Command::Run(args) = Cli::parse().command;
    bus::logging::init();
    let camera = args.camera;
    anyhow::ensure!(
        args.width > 0 && args.height > 0 && args.fps > 0,
        "--width, --height and --fps must be positive"
    );
    let format = FrameFormat {
        width: args.width,
        height: args.height,
        fps: args.fps,
    };
    let node = bus::Node::open(&format!("camera_{camera}"), &args.session)?;
    let publisher = node
        .publisher::<Image>(&node.keys().camera_image(camera), Qos::SENSOR)?
        .with_frame_id(format!("{camera}_camera"));
    let mut status = safety::StatusReporter::new(&node, 1.0)?;
    let _alive = node.declare_alive()?;
    let stop = bus::shutdown::on_terminate()?;
    let started = Instant::now();
    let stall_after = Duration::from_secs_f64(args.stall_s);
    let mut watch = Watch::new(args.fps, stall_after, started);
    let mut source = Some(CameraSource::start(&args.source, format)?);
    let mut restarted = Instant::now();
    let mut last_stamp = Time::default();
    let mut last_report = Instant::now();
    while !stop.load(std::sync::atomic::Ordering::Relaxed)
        && args
            .max_wall_s
            .is_none_or(|s| started.elapsed().as_secs_f64() < s)
    {
        let now = node.clock().now();
        let result = match &source {
            Some(s) => s.next_frame(Duration::from_millis(50)),
            None => Ok(None),
        };
        let change = match result {
            Ok(Some(frame)) => {
                // The capture time, never before the previous frame's (stamps only move forward).
                let captured = Time::from_nanos(
                    (now.as_nanos() - frame.age.as_nanos() as i64).max(last_stamp.as_nanos() + 1),
                );
                last_stamp = captured;
                let image = Image::rgb8(
                    Header::new(captured, ""),
                    frame.width,
                    frame.height,
                    frame.rgb,
                );
                if let Err(err) = publisher.publish_stamped(&image) {
                    tracing::warn!("camera: {err}");
                }
                watch.frame(Instant::now())
            }
            Ok(None) => watch.quiet(Instant::now()),
            Err(err) => {
                status.warn(now, "camera_error", &err.to_string());
                source = None;
                watch.quiet(Instant::now())
            }
        };
        match change {
            Change::Stalled => status.warn(
                now,
                "camera_stalled",
                &format!(
                    "no frame from the {camera} camera for {:.1} s: restarting it",
                    args.stall_s
                ),
            ),
            Change::Recovered => status.report(
                now,
                Status::OK,
                "camera_recovered",
                &format!("the {camera} camera delivers again"),
            ),
            Change::None => {}
        }
        // A stalled source is restarted every stall period until frames come (an RTSP server back up).
        if watch.stalled() && restarted.elapsed() >= stall_after {
            source = None;
            match CameraSource::start(&args.source, format) {
                Ok(s) => source = Some(s),
                Err(err) => status.warn(now, "camera_error", &err.to_string()),
            }
            restarted = Instant::now();
        }
        if last_report.elapsed() >= Duration::from_secs(5) {
            last_report = Instant::now();
            let values = [
                ("frames", watch.frames),
                ("dropped", watch.dropped),
                ("stalls", watch.stalls),
            ]
            .into_iter()
            .map(|(k, v)| KeyValue {
                key: k.into(),
                value: v.to_string(),
            })
            .collect();
            status.report_values(now, Status::OK, "camera_counts", "frames delivered", values);
        }
    }
    Ok(())
}
