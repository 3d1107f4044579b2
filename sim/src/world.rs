//! The world stepped as one: robot, objects, grasping, judge; and what the cameras see.

use crate::body::{Frames, RobotBody};
use crate::math::{Pose, Vec3};
use crate::physics::{bin_boxes, table_boxes, Physics, PHYSICS_DT};
use crate::render::{self, palette, Drawables, Image, Intrinsics, SolidBox};
use crate::robot::{finger_gap, gripper_for_gap, LowLevelCommand, RobotLimits, RobotState};
use crate::scene::{props, SceneSpec, Task};
use crate::task::{EpisodeMetrics, Judge, Snapshot};

/// The default control period, `bus::layout::CONTROL_DT`: commands are applied and the judge looks every 10 ms.
/// [`World::step_for`] takes any other period (250 Hz for a base loop like TidyBot++'s).
pub use bus::layout::CONTROL_DT;

/// The policy's image size (docs/spec/policy.md): both cameras render 84x84 unless asked otherwise.
pub const POLICY_IMAGE: (u32, u32) = (84, 84);

pub use bus::Camera;

/// Vertical field of view (degrees): the base camera sees the floor from 7 to 83 degrees below the horizon, the
/// wrist camera the space between and beyond the fingers.
pub fn fov_y_deg(camera: Camera) -> f64 {
    match camera {
        Camera::Base => 76.0,
        Camera::Wrist => 70.0,
    }
}

/// The pinhole model of `camera` at an image size.
pub fn intrinsics(camera: Camera, width: u32, height: u32) -> Intrinsics {
    Intrinsics {
        width,
        height,
        fov_y_deg: fov_y_deg(camera),
    }
}

pub struct World {
    spec: SceneSpec,
    robot: RobotState,
    limits: RobotLimits,
    body: RobotBody,
    physics: Physics,
    judge: Judge,
    /// Simulated time in whole nanoseconds, so any mix of periods adds up exactly.
    elapsed_ns: i64,
    ticks: u64,
    tool: Pose,
}

impl World {
    pub fn new(task: Task, seed: u64) -> Self {
        Self::from_spec(SceneSpec::generate(task, seed))
    }

    pub fn from_spec(spec: SceneSpec) -> Self {
        let robot = RobotState::at_home();
        let body = RobotBody::new(&urdf::RobotModel::tidybot());
        let physics = Physics::new(&spec);
        let judge = Judge::new(&spec, physics.cube_pose().translation);
        let tool = body.frames(&robot).tool;
        Self {
            spec,
            robot,
            limits: RobotLimits::default(),
            body,
            physics,
            judge,
            elapsed_ns: 0,
            ticks: 0,
            tool,
        }
    }

    pub fn spec(&self) -> &SceneSpec {
        &self.spec
    }

    pub fn robot(&self) -> &RobotState {
        &self.robot
    }

    pub fn limits(&self) -> &RobotLimits {
        &self.limits
    }

    pub fn time_s(&self) -> f64 {
        self.elapsed_ns as f64 * 1e-9
    }

    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    pub fn cube_pose(&self) -> Pose {
        self.physics.cube_pose()
    }

    pub fn is_holding(&self) -> bool {
        self.physics.is_holding()
    }

    pub fn frames(&self) -> Frames {
        self.body.frames(&self.robot)
    }

    pub fn metrics(&self) -> &EpisodeMetrics {
        self.judge.metrics()
    }

    pub fn success(&self) -> bool {
        self.judge.metrics().success
    }

    pub fn done(&self) -> bool {
        self.judge.done()
    }

    /// One control tick of the default period ([`CONTROL_DT`]) under `command`.
    pub fn step(&mut self, command: &LowLevelCommand) {
        self.step_for(command, CONTROL_DT);
    }

    /// One control tick of `dt` seconds under `command`, in physics steps of at most [`PHYSICS_DT`].
    pub fn step_for(&mut self, command: &LowLevelCommand, dt: f64) {
        let substeps = (dt / PHYSICS_DT).ceil().max(1.0) as usize;
        let h = dt / substeps as f64;
        for substep in 1..=substeps {
            let now = command.earlier_by(dt - substep as f64 * h);
            self.robot.step(&now, &self.limits, h);
            let previous_tool = self.tool;
            self.tool = self.body.frames(&self.robot).tool;
            self.update_grasp(&previous_tool, h);
            self.physics.step(&self.tool, &self.robot.base_pose, h);
        }
        self.ticks += 1;
        self.elapsed_ns += (dt * 1e9).round() as i64;
        let cube = self.physics.cube_pose().translation;
        self.judge.update(&Snapshot {
            time_s: self.time_s(),
            cube,
            cube_speed: self.physics.cube_velocity().length(),
            holding: self.physics.is_holding(),
            base_pose: self.robot.base_pose,
        });
    }

    /// Grasp when closing fingers reach a cube that sits between the pads; release when the fingers open
    /// from it.
    fn update_grasp(&mut self, previous_tool: &Pose, dt: f64) {
        if self.physics.is_holding() {
            let stop = self.robot.gripper_stop.unwrap_or(1.0);
            if self.robot.gripper_target < stop - 0.05 {
                let velocity = (self.tool.translation - previous_tool.translation) / dt as f32;
                self.physics.release(velocity);
                self.robot.gripper_stop = None;
            }
            return;
        }
        if self.robot.gripper_target <= self.robot.gripper {
            return; // not closing
        }
        let cube = self.physics.cube_pose();
        let in_tool = self.tool.inverse() * cube;
        let local = in_tool.translation;
        // Half-width of the (possibly turned) cube along the closing axis (tool x).
        let h = props::CUBE_HALF as f32;
        let rotation = in_tool.rotation;
        let extent = h
            * ((rotation * Vec3::X).x.abs()
                + (rotation * Vec3::Y).x.abs()
                + (rotation * Vec3::Z).x.abs());
        let half_gap = 0.5 * finger_gap(self.robot.gripper) as f32;
        let between_pads =
            local.x.abs() < 0.02 && local.y.abs() < 0.03 && (-0.03..0.05).contains(&local.z);
        if between_pads && half_gap <= extent + 0.002 {
            self.physics.attach(&self.tool);
            let stop = gripper_for_gap(2.0 * extent as f64);
            self.robot.gripper_stop = Some(stop);
            self.robot.gripper = self.robot.gripper.min(stop);
        }
    }

    /// Everything the cameras can see.
    pub fn drawables(&self) -> Drawables {
        let solid = |(pose, half): (Pose, [f64; 3]), colour| SolidBox {
            pose,
            half: Vec3::new(half[0] as f32, half[1] as f32, half[2] as f32),
            colour,
            casts_shadow: false,
        };
        let mut boxes: Vec<SolidBox> = table_boxes(&self.spec.table)
            .into_iter()
            .map(|b| solid(b, palette::TABLE))
            .chain(
                bin_boxes(&self.spec.bin)
                    .into_iter()
                    .map(|b| solid(b, palette::BIN)),
            )
            .collect();
        let h = props::CUBE_HALF as f32;
        boxes.push(SolidBox {
            pose: self.physics.cube_pose(),
            half: Vec3::splat(h),
            colour: palette::CUBE,
            casts_shadow: true,
        });
        boxes.extend(self.body.solids(&self.robot));
        Drawables { boxes }
    }

    pub fn render(&self, camera: Camera, width: u32, height: u32) -> Image {
        let frames = self.frames();
        let pose = match camera {
            Camera::Base => frames.base_camera,
            Camera::Wrist => frames.wrist_camera,
        };
        render::render(&self.drawables(), &pose, &intrinsics(camera, width, height))
    }

    /// Moves the cube (tests and scene edits): teleports it and lets it settle from there.
    pub fn place_cube(&mut self, pose: Pose) {
        self.physics.set_cube_pose(pose);
    }
}
