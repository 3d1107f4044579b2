//! `replay export DATASET EPISODE --mcap OUT`: a recorded episode after the fact as a ROS 2 bag in MCAP, in
//! standard messages Foxglove and `ros2 bag` show without our types: both cameras as `sensor_msgs/Image`,
//! the observed and the commanded base pose (odom) and tool pose (the arm's base_link) as
//! `geometry_msgs/PoseStamped`, the gripper as a one-joint `sensor_msgs/JointState`, and a START event
//! naming the task. A dataset keeps the tool's pose, not the joints, so no arm joints are made up.
//! Stamps are the frames' timestamps from the episode's start.

use std::path::Path;

use anyhow::{bail, Result};
use bus::msg::geometry_msgs::{Pose, PoseStamped};
use bus::msg::sensor_msgs::{Image, JointState};
use bus::msg::tidybot_msgs::EpisodeEvent;
use bus::msg::Header;
use bus::{Camera, Keys, Time};
use dataset::Dataset;
use urdf::links;

use crate::bag::{BagSummary, BagWriter};

/// A planar pose (x, y, yaw) in odom as a pose message.
fn planar(x: f64, y: f64, yaw: f64) -> Pose {
    let (s, c) = (0.5 * yaw).sin_cos();
    Pose::new([x, y, 0.0], [0.0, 0.0, s, c])
}

fn pose(stamp: Time, frame: &str, pose: Pose) -> PoseStamped {
    PoseStamped {
        header: Header::new(stamp, frame),
        pose,
    }
}

fn gripper(stamp: Time, value: f64) -> JointState {
    JointState {
        header: Header::new(stamp, ""),
        name: vec!["gripper".into()],
        position: vec![value],
        velocity: Vec::new(),
        effort: Vec::new(),
    }
}

/// Writes episode `index` of `dataset` to `out`, its topics under the default robot's name as the live bag
/// has them (a dataset does not say which robot recorded it).
pub fn export_mcap(dataset: &Path, index: usize, out: &Path) -> Result<BagSummary> {
    let keys = Keys::default();
    let topic = |part: &str, name: &str| keys.topic(part, name);
    let d = Dataset::open(dataset)?;
    let frames = d.load_episode(index)?;
    let row = &d.episodes()[index];
    let mut bag = BagWriter::create(out)?;
    let start = EpisodeEvent {
        header: Header::new(Time::from_nanos(0), ""),
        kind: EpisodeEvent::START,
        episode_index: index as u32,
        task: row.task.clone(),
        ..Default::default()
    };
    bag.write(&keys.episode_event(), &start, Time::from_nanos(0))?;
    for (k, f) in frames.iter().enumerate() {
        let (s, a) = (&f.state, &f.action);
        if s.len() != bus::layout::STATE_DIM || a.len() != bus::layout::ACTION_DIM {
            bail!("episode {index} frame {k}: not this robot's state and action");
        }
        let t = Time::from_secs_f64(f.timestamp as f64);
        let s: Vec<f64> = s.iter().map(|&v| v as f64).collect();
        let a: Vec<f64> = a.iter().map(|&v| v as f64).collect();
        let camera_frames = [links::BASE_CAMERA, links::WRIST_CAMERA];
        for ((camera, frame), image) in Camera::ALL.into_iter().zip(camera_frames).zip(&f.images) {
            let rgb = image.decode()?;
            let msg = Image::rgb8(Header::new(t, frame), rgb.width, rgb.height, rgb.rgb);
            bag.write(&keys.camera_image(camera), &msg, t)?;
        }
        let observed_tool = Pose::new([s[3], s[4], s[5]], [s[6], s[7], s[8], s[9]]);
        let r6: [f64; 6] = std::array::from_fn(|i| a[6 + i]);
        let commanded_tool = Pose::new(
            [a[3], a[4], a[5]],
            bus::rotation::rotation_6d_to_quaternion(&r6),
        );
        let poses = [
            (
                "observation",
                "base_pose",
                links::ODOM,
                planar(s[0], s[1], s[2]),
            ),
            ("observation", "tool_pose", links::ARM_BASE, observed_tool),
            ("action", "base_pose", links::ODOM, planar(a[0], a[1], a[2])),
            ("action", "tool_pose", links::ARM_BASE, commanded_tool),
        ];
        for (part, name, frame, p) in poses {
            bag.write(&topic(part, name)?, &pose(t, frame, p), t)?;
        }
        bag.write(&topic("observation", "gripper")?, &gripper(t, s[10]), t)?;
        bag.write(&topic("action", "gripper")?, &gripper(t, a[12]), t)?;
    }
    bag.finish()
}
