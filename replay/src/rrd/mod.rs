//! One rerun recording (`.rrd`) per episode: both cameras, the state and the commanded action as scalars,
//! base and tool paths in 3-D, episode events and, from the simulator, its scene, on two explicit timelines
//! (`step` and `robot_time`). The file appears under its name only once complete (rerun writes its footer
//! when the stream is dropped), so a killed process leaves no half-written recording behind a real name.
//! Where the robot's joints are known, the robot itself is in it too ([`robot`]), and every recording opens
//! with the layout of [`blueprint`].

mod blueprint;
pub mod robot;
pub mod timed;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use bus::layout::{ACTION_NAMES, STATE_NAMES};

use dataset::RgbImage;
use robot::{RobotConfiguration, RobotDrawing};
use timed::At;

/// Height of the arm's base_link above the floor on the mobile base (the URDF's arm mount).
const ARM_MOUNT_Z: f32 = 0.335;

pub struct EpisodeRecorder {
    stream: Option<rerun::RecordingStream>,
    partial: PathBuf,
    base_path: Vec<[f32; 3]>,
    tool_path: Vec<[f32; 3]>,
    /// Made, and its static part logged, at the first step that knows the joints.
    robot: Option<RobotDrawing>,
}

/// The tool position in the world from an 11-D state (base pose in odom, tool position in base_link).
fn tool_in_world(state: &[f32]) -> [f32; 3] {
    let (s, c) = state[2].sin_cos();
    let (px, py, pz) = (state[3], state[4], state[5]);
    [
        state[0] + c * px - s * py,
        state[1] + s * px + c * py,
        ARM_MOUNT_Z + pz,
    ]
}

/// `id` as one plain file-name component: ASCII letters, digits, `-`, `_` and `.` kept (a leading `.`
/// dropped), anything else (`/`, `\`, NUL, spaces, ...) as `_`, at most 100 bytes.
pub fn file_name_part(id: &str) -> String {
    let mut part: String = id
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .take(100)
        .collect();
    while part.starts_with('.') {
        part.remove(0);
    }
    if part.is_empty() {
        part.push('_');
    }
    part
}

impl EpisodeRecorder {
    /// Starts a recording that [`EpisodeRecorder::finish`] will put at a final path.
    /// `recording_id` may come from the network (an episode event's controller and task): it names the
    /// file only through `file_name_part`, so it cannot leave `dir` or fail to be a file name.
    pub fn create(dir: &Path, recording_id: &str) -> Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let partial = dir.join(format!(".{}.partial.rrd", file_name_part(recording_id)));
        let stream = rerun::RecordingStreamBuilder::new(blueprint::APPLICATION_ID)
            .recording_id(recording_id)
            .save(&partial)
            .with_context(|| format!("creating {}", partial.display()))?;
        blueprint::send_episode_layout(&stream)?;
        // Only our explicit timelines: a wall-clock one would differ between identical runs.
        stream.set_log_time_enabled(false);
        Ok(Self {
            stream: Some(stream),
            partial,
            base_path: Vec::new(),
            tool_path: Vec::new(),
            robot: None,
        })
    }

    fn stream(&self) -> &rerun::RecordingStream {
        self.stream.as_ref().expect("the stream lives until finish")
    }

    fn at(&self, step: i64, robot_time_s: f64) -> At<'_> {
        At::new(self.stream(), step, robot_time_s)
    }

    /// One step: both camera images, the state and action, where base and tool are now. The paths they
    /// trace are logged once, whole, when the recording finishes: re-logging the path so far at every step
    /// made a file grow with the square of the episode's length.
    pub fn step(
        &mut self,
        step: i64,
        robot_time_s: f64,
        images: [&RgbImage; 2],
        state: &[f32],
        action: &[f32],
    ) -> Result<()> {
        let at = self.at(step, robot_time_s);
        for (name, image) in ["camera/base", "camera/wrist"].iter().zip(images) {
            at.log(
                *name,
                &rerun::Image::from_rgb24(image.rgb.clone(), [image.width, image.height]),
            );
        }
        for (name, v) in STATE_NAMES.iter().zip(state) {
            at.log(format!("state/{name}"), &rerun::Scalars::single(*v as f64));
        }
        for (name, v) in ACTION_NAMES.iter().zip(action) {
            at.log(format!("action/{name}"), &rerun::Scalars::single(*v as f64));
        }
        if state.len() >= 6 {
            let (base, tool) = ([state[0], state[1], 0.0], tool_in_world(state));
            at.log("world/base", &rerun::Points3D::new([base]));
            at.log("world/tool", &rerun::Points3D::new([tool]));
            self.base_path.push(base);
            self.tool_path.push(tool);
        }
        Ok(())
    }

    /// Where the robot is at `step`: every link where the joints put it, fingers and joint positions.
    pub fn robot(&mut self, step: i64, robot_time_s: f64, at: &RobotConfiguration) -> Result<()> {
        if self.robot.is_none() {
            let drawing = RobotDrawing::new();
            drawing.log_static(self.stream())?;
            self.robot = Some(drawing);
        }
        let drawing = self.robot.as_ref().expect("made above");
        drawing.log_step(&self.at(step, robot_time_s), at);
        Ok(())
    }

    /// A chunk the policy produced: its tool and base positions as predicted paths (the action's first six
    /// columns are base pose and tool position, as the state's) and the inference latency.
    pub fn chunk(
        &mut self,
        step: i64,
        robot_time_s: f64,
        actions: &[Vec<f32>],
        latency_s: f64,
    ) -> Result<()> {
        let rows = actions.iter().filter(|a| a.len() >= 6);
        let tool: Vec<[f32; 3]> = rows.clone().map(|a| tool_in_world(a)).collect();
        let base: Vec<[f32; 3]> = rows.map(|a| [a[0], a[1], 0.0]).collect();
        let at = self.at(step, robot_time_s);
        at.log(
            "world/predicted/tool_path",
            &rerun::LineStrips3D::new([tool]),
        );
        at.log(
            "world/predicted/base_path",
            &rerun::LineStrips3D::new([base]),
        );
        at.log(
            "policy/latency_ms",
            &rerun::Scalars::single(latency_s * 1e3),
        );
        Ok(())
    }

    /// The simulated scene as it starts: cube, bin and table as static boxes under `world/scene/`, in the
    /// odometry frame the paths are drawn in, so a rollout can be read against where the cube really was
    /// (a grasp that closed beside it, a bin the base never turned to).
    pub fn scene(&mut self, scene: &sim::SceneSpec) -> Result<()> {
        use sim::scene::props;
        let rec = self.stream();
        let boxed = |placement: &sim::scene::Placement,
                     z: f64,
                     half: [f64; 3],
                     rgb: [u8; 3],
                     label: &str| {
            rerun::Boxes3D::from_centers_and_half_sizes(
                [[placement.x as f32, placement.y as f32, z as f32]],
                [[half[0] as f32, half[1] as f32, half[2] as f32]],
            )
            .with_rotation_axis_angles([rerun::RotationAxisAngle::new(
                [0.0, 0.0, 1.0],
                rerun::Angle::from_radians(placement.yaw as f32),
            )])
            .with_colors([rerun::Color::from_rgb(rgb[0], rgb[1], rgb[2])])
            .with_labels([label.to_string()])
        };
        let cube = props::CUBE_HALF;
        rec.log_static(
            "world/scene/cube",
            &boxed(&scene.cube, cube, [cube; 3], [220, 30, 30], "cube (start)"),
        )?;
        let bin_half_height = props::BIN_HEIGHT / 2.0;
        rec.log_static(
            "world/scene/bin",
            &boxed(
                &scene.bin,
                bin_half_height,
                [props::BIN_HALF, props::BIN_HALF, bin_half_height],
                [40, 80, 220],
                "bin",
            ),
        )?;
        let top = props::TABLE_TOP / 2.0;
        rec.log_static(
            "world/scene/table",
            &boxed(
                &scene.table,
                props::TABLE_HEIGHT - top,
                [props::TABLE_HALF[0], props::TABLE_HALF[1], top],
                [140, 100, 60],
                "table",
            ),
        )?;
        Ok(())
    }

    /// An episode event (start, end, success, ...).
    pub fn event(&mut self, step: i64, robot_time_s: f64, text: &str) -> Result<()> {
        self.at(step, robot_time_s)
            .log("events", &rerun::TextLog::new(text.to_string()));
        Ok(())
    }

    /// Completes the file (its footer is written when the stream drops) and moves it to `path`.
    pub fn finish(mut self, path: &Path) -> Result<PathBuf> {
        if !self.tool_path.is_empty() {
            let rec = self.stream();
            rec.log_static(
                "world/base_path",
                &rerun::LineStrips3D::new([self.base_path.clone()]),
            )?;
            rec.log_static(
                "world/tool_path",
                &rerun::LineStrips3D::new([self.tool_path.clone()]),
            )?;
        }
        if let Some(stream) = self.stream.take() {
            stream.flush_blocking()?;
            drop(stream);
        }
        std::fs::rename(&self.partial, path)
            .with_context(|| format!("moving {} to {}", self.partial.display(), path.display()))?;
        Ok(path.to_path_buf())
    }
}

impl Drop for EpisodeRecorder {
    fn drop(&mut self) {
        // Abandoned (an error, or a crash unwinding): no partial file stays behind.
        if self.stream.take().is_some() {
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_from_the_network_stay_one_file_name_inside_the_directory() {
        for (id, part) in [
            ("policy-lift_cube-seed-3", "policy-lift_cube-seed-3"),
            ("/../../x", "_.._.._x"),
            ("..", "_"),
            ("a/b\\c d\0e", "a_b_c_d_e"),
        ] {
            assert_eq!(file_name_part(id), part);
        }
        let dir = tempfile::tempdir().unwrap();
        let inner = dir.path().join("a/b");
        let recorder = EpisodeRecorder::create(&inner, "/../../outside").unwrap();
        assert_eq!(recorder.partial.parent(), Some(inner.as_path()));
        let made: Vec<_> = std::fs::read_dir(&inner).unwrap().flatten().collect();
        assert_eq!(made.len(), 1, "{made:?}");
        assert!(!dir.path().join("outside.partial.rrd").exists());
    }

    /// The bytes of a finished recording of `steps` steps (tiny images: the rest of a step is what grows).
    fn recorded_bytes(steps: i64) -> u64 {
        let dir = tempfile::tempdir().unwrap();
        let mut recorder = EpisodeRecorder::create(dir.path(), "growth").unwrap();
        let image = RgbImage {
            width: 2,
            height: 2,
            rgb: vec![7; 12],
        };
        for k in 0..steps {
            let state: Vec<f32> = (0..11)
                .map(|i| (k as f32 * 0.01).sin() + i as f32)
                .collect();
            recorder
                .step(k, k as f64 * 0.1, [&image, &image], &state, &[0.0; 13])
                .unwrap();
        }
        let path = recorder.finish(&dir.path().join("growth.rrd")).unwrap();
        std::fs::metadata(path).unwrap().len()
    }

    #[test]
    fn a_recording_grows_linearly_with_the_episode() {
        // Re-logging the whole path at every step made 4x the steps about 9x the bytes.
        let (short, long) = (recorded_bytes(200), recorded_bytes(800));
        let ratio = long as f64 / short as f64;
        assert!(
            ratio < 4.6,
            "800 steps take {long} bytes, 200 steps {short}: {ratio:.2}x"
        );
    }
}
