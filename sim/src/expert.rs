//! The scripted expert: privileged state in (true cube and bin poses), teleop-level commands out (base target,
//! tool target, gripper), the same interface a human teleoperator drives. Approach, grasp, carry, place, with
//! seeded variation in offsets, speeds and pauses so no two demonstrations are the same.

use std::f64::consts::FRAC_PI_2;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use urdf::kinematics::na;
use urdf::{ArmFrame, ArmKinematics, Pose, RobotModel};

use crate::math::{pose_from_urdf, pose_to_urdf, yaw_of};
use crate::scene::Task;
use crate::stack::TeleopCommand;
use crate::world::World;

/// The expert acts at the policy rate.
pub const STEP_S: f64 = 0.1;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Approach,
    PreGrasp,
    Descend,
    Close,
    Reopen,
    Lift,
    Carry,
    AboveBin,
    Open,
    Retreat,
    Hold,
}

/// Seeded style of one demonstration.
#[derive(Debug, Clone, Copy)]
struct Style {
    /// Distance from the base centre to the object when picking or placing (metres).
    reach: f64,
    lateral: f64,
    heading_offset: f64,
    /// Cartesian speed of the hand target (m/s) and of the base target (m/s).
    hand_speed: f64,
    base_speed: f64,
    pause_s: f64,
    lift: f64,
}

/// Where the base stops for the arm to work: ranges of the distance ahead of the base centre and of the
/// sideways offset (metres). A policy ends `cube_to_bin`'s drives of up to 1.2 m several centimetres away from
/// where the expert stops (up to 9 cm sideways and 0.48-0.68 m ahead at its first grasp in the CP-1 rollouts
/// of `docs/comparison_cube_to_bin.md`, against the expert's 3 cm), and its arm, having only seen the narrow
/// spread, then closes the gripper where the cube usually is. So that task's demonstrations stop over a wider
/// spread, and show the arm reaching for the cube where it is. `lift_cube`'s drives are a few centimetres and
/// keep the narrow spread (the draws are the same, so its demonstrations are unchanged).
fn stand_off_spread(task: Task) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    match task {
        Task::CubeToBin => (0.52..0.68, -0.08..0.08),
        Task::LiftCube => (0.57..0.63, -0.03..0.03),
    }
}

/// How far off the base's heading (radians) the bin's centre may be for the base camera to see the whole bin
/// while the arm picks (the camera sees 38 degrees either side; the bin is 30 cm wide).
const KEEP_IN_VIEW_RAD: f64 = 0.40;

pub struct Expert {
    task: Task,
    style: Style,
    arm: ArmKinematics,
    phase: Phase,
    phase_time_s: f64,
    attempts: u32,
    command: Option<TeleopCommand>,
    goal: Option<Goal>,
    /// Yaw of the grasp (world), fixed when the pre-grasp starts.
    grasp_yaw: f64,
}

/// A top-down tool orientation whose closing axis (tool x) points along world yaw `yaw`, expressed in the
/// arm's base frame of a base turned by `base_theta`.
fn top_down(yaw: f64, base_theta: f64) -> [f64; 4] {
    let a = yaw - base_theta;
    let x = na::Vector3::new(a.cos(), a.sin(), 0.0);
    let z = na::Vector3::new(0.0, 0.0, -1.0);
    let y = z.cross(&x);
    let r = na::Rotation3::from_basis_unchecked(&[x, y, z]);
    let q = na::UnitQuaternion::from_rotation_matrix(&r).into_inner();
    [q.i, q.j, q.k, q.w]
}

/// Moves `from` toward `to` by at most `max_step` metres and `max_angle` radians.
fn move_toward(from: &Pose, to: &Pose, max_step: f64, max_angle: f64) -> Pose {
    let d = from.distance_to(to);
    let t = if d > max_step { max_step / d } else { 1.0 };
    let position: [f64; 3] =
        std::array::from_fn(|i| from.position[i] + t * (to.position[i] - from.position[i]));
    let a = from.to_isometry().rotation;
    let b = to.to_isometry().rotation;
    let angle = a.angle_to(&b);
    let s = if angle > max_angle {
        max_angle / angle
    } else {
        1.0
    };
    let rotation = a.slerp(&b, s);
    Pose::from_isometry(&na::Isometry3::from_parts(
        na::Translation3::new(position[0], position[1], position[2]),
        rotation,
    ))
}

/// What the current phase is heading for.
#[derive(Debug, Clone, Copy)]
struct Goal {
    base: [f64; 3],
    arm: Pose,
    gripper: f64,
}

impl Expert {
    pub fn new(task: Task, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xE4BE_7000_0000_0000);
        let (reach, lateral) = stand_off_spread(task);
        let style = Style {
            reach: rng.random_range(reach),
            lateral: rng.random_range(lateral),
            heading_offset: rng.random_range(-0.12..0.12),
            hand_speed: rng.random_range(0.20..0.32),
            base_speed: rng.random_range(0.35..0.48),
            pause_s: rng.random_range(0.0..0.4),
            lift: rng.random_range(0.14..0.19),
        };
        Self {
            task,
            style,
            arm: ArmKinematics::new(&RobotModel::tidybot(), ArmFrame::Tool)
                .expect("the URDF has the arm"),
            phase: Phase::Approach,
            phase_time_s: 0.0,
            attempts: 0,
            command: None,
            goal: None,
            grasp_yaw: 0.0,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// A world point (metres) in the arm's base frame of the robot as it stands now.
    fn in_arm_frame(world: &World, p: [f64; 3]) -> [f64; 3] {
        let arm_base = pose_to_urdf(&world.frames().arm_base).to_isometry();
        let local = arm_base.inverse_transform_point(&na::Point3::new(p[0], p[1], p[2]));
        [local.x, local.y, local.z]
    }

    /// Where the base should stand to work on `target` (world x, y) seen from `from`: `reach` short of it,
    /// facing it.
    fn stand_off(&self, from: [f64; 3], target: [f64; 2]) -> [f64; 3] {
        self.stand_off_heading(from, target, self.direct_heading(from, target))
    }

    /// The heading of a base at `from` that faces `target`, with this demonstration's offset.
    fn direct_heading(&self, from: [f64; 3], target: [f64; 2]) -> f64 {
        (target[1] - from[1]).atan2(target[0] - from[0]) + self.style.heading_offset
    }

    /// The base pose `reach` short of `target` along `heading` (and `lateral` to its right), turned from
    /// `from`'s heading the short way.
    fn stand_off_heading(&self, from: [f64; 3], target: [f64; 2], heading: f64) -> [f64; 3] {
        let (s, c) = heading.sin_cos();
        let (r, l) = (self.style.reach, self.style.lateral);
        let theta = from[2] + arm::joints::wrap_angle(heading - from[2]);
        [target[0] - c * r + s * l, target[1] - s * r - c * l, theta]
    }

    /// The stand-off for picking `target` from which `keep_in_view` (the bin) is in the base camera's view, as
    /// a teleoperator who will carry the cube there stands: the direct stand-off walked around the target
    /// the least angle that puts `keep_in_view` within [`KEEP_IN_VIEW_RAD`] of the heading (up to a
    /// quarter turn either way, so the straight drive there passes no nearer the target than ~0.5 m). A
    /// policy that sees its last two frames cannot remember a bin it passed on the way.
    fn stand_off_seeing(
        &self,
        from: [f64; 3],
        target: [f64; 2],
        keep_in_view: [f64; 2],
    ) -> [f64; 3] {
        let direct = self.direct_heading(from, target);
        let off_view = |heading: f64| {
            let p = self.stand_off_heading(from, target, heading);
            let bearing = (keep_in_view[1] - p[1]).atan2(keep_in_view[0] - p[0]);
            arm::joints::wrap_angle(bearing - heading).abs()
        };
        const STEP_RAD: f64 = 0.02;
        let turns = (0..=(FRAC_PI_2 / STEP_RAD) as i32)
            .flat_map(|k| [k, -k])
            .map(|k| direct + k as f64 * STEP_RAD);
        let heading = turns
            .clone()
            .find(|&h| off_view(h) <= KEEP_IN_VIEW_RAD)
            .unwrap_or_else(|| {
                turns
                    .min_by(|a, b| off_view(*a).total_cmp(&off_view(*b)))
                    .expect("at least the direct heading")
            });
        self.stand_off_heading(from, target, heading)
    }

    fn cube_xyz(world: &World) -> [f64; 3] {
        let t = world.cube_pose().translation;
        [t.x as f64, t.y as f64, t.z as f64]
    }

    /// The goal of `phase`, fixed when it starts.
    fn goal_for(&mut self, phase: Phase, world: &World, measured_tool: &Pose) -> Goal {
        let state = world.robot();
        let theta = state.base_pose[2];
        let previous = self.goal.unwrap_or(Goal {
            base: state.base_pose,
            arm: *measured_tool,
            gripper: 0.0,
        });
        let ready = |yaw_in_arm: f64| Pose {
            position: [0.42, 0.0, 0.10],
            quaternion: top_down(yaw_in_arm, 0.0),
        };
        let cube = Self::cube_xyz(world);
        match phase {
            Phase::Approach => Goal {
                base: match self.task {
                    Task::CubeToBin => {
                        let bin = world.spec().bin;
                        self.stand_off_seeing(state.base_pose, [cube[0], cube[1]], [bin.x, bin.y])
                    }
                    Task::LiftCube => self.stand_off(state.base_pose, [cube[0], cube[1]]),
                },
                arm: ready(0.0),
                gripper: 0.0,
            },
            Phase::PreGrasp | Phase::Descend => {
                if phase == Phase::PreGrasp {
                    // Fingers on two faces of the cube: the quarter turn nearest the hand's yaw.
                    let cube_yaw = yaw_of(&world.cube_pose());
                    let hand_yaw = theta + yaw_of(&pose_from_urdf(measured_tool));
                    let k = ((hand_yaw - cube_yaw) / FRAC_PI_2).round();
                    self.grasp_yaw = cube_yaw + k * FRAC_PI_2;
                }
                let above = if phase == Phase::PreGrasp { 0.14 } else { 0.03 };
                Goal {
                    base: previous.base,
                    arm: Pose {
                        position: Self::in_arm_frame(world, [cube[0], cube[1], cube[2] + above]),
                        quaternion: top_down(self.grasp_yaw, theta),
                    },
                    gripper: 0.0,
                }
            }
            Phase::Close => Goal {
                gripper: 1.0,
                ..previous
            },
            Phase::Reopen => {
                let mut arm = previous.arm;
                arm.position[2] += 0.06;
                Goal {
                    arm,
                    gripper: 0.0,
                    ..previous
                }
            }
            Phase::Lift => {
                let mut arm = previous.arm;
                arm.position[2] += self.style.lift;
                Goal {
                    arm,
                    gripper: 1.0,
                    ..previous
                }
            }
            Phase::Carry => {
                let bin = world.spec().bin;
                Goal {
                    base: self.stand_off(state.base_pose, [bin.x, bin.y]),
                    arm: Pose {
                        position: [0.45, 0.0, -0.04],
                        quaternion: previous.arm.quaternion,
                    },
                    gripper: 1.0,
                }
            }
            Phase::AboveBin => {
                let bin = world.spec().bin;
                Goal {
                    arm: Pose {
                        position: Self::in_arm_frame(world, [bin.x, bin.y, 0.28]),
                        quaternion: previous.arm.quaternion,
                    },
                    ..previous
                }
            }
            Phase::Open => Goal {
                gripper: 0.0,
                ..previous
            },
            Phase::Retreat => Goal {
                arm: ready(yaw_of(&pose_from_urdf(&previous.arm))),
                gripper: 0.0,
                ..previous
            },
            Phase::Hold => previous,
        }
    }

    /// Whether the robot has arrived at the goal (commanded and measured).
    fn arrived(
        &self,
        world: &World,
        command: &TeleopCommand,
        goal: &Goal,
        measured_tool: &Pose,
    ) -> bool {
        let base = world.robot().base_pose;
        let base_error = (base[0] - goal.base[0]).hypot(base[1] - goal.base[1]);
        let heading_error = arm::joints::wrap_angle(base[2] - goal.base[2]).abs();
        command.arm_target.distance_to(&goal.arm) < 1e-6
            && command.base_target == goal.base
            && measured_tool.distance_to(&goal.arm) < 0.01
            && measured_tool.rotation_angle_to(&goal.arm) < 0.05
            && base_error < 0.02
            && heading_error < 0.03
    }

    /// The phase that follows the current one, if it is over.
    fn next_phase(&mut self, world: &World, arrived: bool) -> Option<Phase> {
        let t = self.phase_time_s;
        let holding = world.is_holding();
        match self.phase {
            Phase::Approach => (arrived || t > 20.0).then_some(Phase::PreGrasp),
            Phase::PreGrasp => (arrived || t > 8.0).then_some(Phase::Descend),
            Phase::Descend => {
                ((arrived && t > self.style.pause_s) || t > 6.0).then_some(Phase::Close)
            }
            Phase::Close if holding && t > 0.4 => Some(Phase::Lift),
            Phase::Close => (t > 1.5).then_some(Phase::Reopen),
            Phase::Reopen if t > 0.8 => {
                self.attempts += 1;
                Some(if self.attempts >= 3 {
                    Phase::Hold
                } else {
                    Phase::PreGrasp
                })
            }
            Phase::Lift if !holding => Some(Phase::Reopen),
            Phase::Lift if arrived || t > 5.0 => Some(match self.task {
                Task::LiftCube => Phase::Hold,
                Task::CubeToBin => Phase::Carry,
            }),
            Phase::Carry if !holding => Some(Phase::Reopen),
            Phase::Carry => (arrived || t > 20.0).then_some(Phase::AboveBin),
            Phase::AboveBin => (arrived || t > 8.0).then_some(Phase::Open),
            Phase::Open => (t > 1.0).then_some(Phase::Retreat),
            Phase::Retreat => (arrived || t > 5.0).then_some(Phase::Hold),
            _ => None,
        }
    }

    /// The next command, from the world as it is now.
    pub fn act(&mut self, world: &World) -> TeleopCommand {
        let state = *world.robot();
        let measured_tool = self.arm.fk(&state.joints);
        let mut command = self.command.unwrap_or(TeleopCommand {
            base_target: state.base_pose,
            arm_target: measured_tool,
            gripper: 0.0,
        });
        let mut goal = match self.goal {
            Some(goal) => goal,
            None => self.goal_for(Phase::Approach, world, &measured_tool),
        };
        self.goal = Some(goal);
        let arrived = self.arrived(world, &command, &goal, &measured_tool);
        if let Some(next) = self.next_phase(world, arrived) {
            goal = self.goal_for(next, world, &measured_tool);
            self.goal = Some(goal);
            self.phase = next;
            self.phase_time_s = 0.0;
        }
        command.arm_target = move_toward(
            &command.arm_target,
            &goal.arm,
            self.style.hand_speed * STEP_S,
            1.2 * STEP_S,
        );
        let (max_step, max_turn) = (self.style.base_speed * STEP_S, 0.9 * STEP_S);
        command.base_target = match (self.task, self.phase) {
            // The stand-off can face the cube from the side (to see the bin, `stand_off_seeing`): turning
            // there at once would lose the cube from the base camera for most of the drive.
            (Task::CubeToBin, Phase::Approach) => {
                let cube = Self::cube_xyz(world);
                step_base_target_looking_at(
                    &command.base_target,
                    &goal.base,
                    [cube[0], cube[1]],
                    max_step,
                    max_turn,
                )
            }
            _ => step_base_target(&command.base_target, &goal.base, max_step, max_turn),
        };
        command.gripper = goal.gripper;
        self.command = Some(command);
        self.phase_time_s += STEP_S;
        command
    }
}

/// Moves a base target toward `goal` by at most `max_step` metres and `max_turn` radians.
fn step_base_target(from: &[f64; 3], goal: &[f64; 3], max_step: f64, max_turn: f64) -> [f64; 3] {
    let (dx, dy) = (goal[0] - from[0], goal[1] - from[1]);
    let d = dx.hypot(dy);
    let t = if d > max_step { max_step / d } else { 1.0 };
    let dtheta = goal[2] - from[2];
    let turn = dtheta.clamp(-max_turn, max_turn);
    if t == 1.0 && turn == dtheta {
        return *goal;
    }
    [from[0] + t * dx, from[1] + t * dy, from[2] + turn]
}

/// As [`step_base_target`], with the heading on the way keeping `look_at` where the goal's heading will have it
/// (the bearing to it plus the goal's offset from that bearing), so what the base drives to stays in view.
fn step_base_target_looking_at(
    from: &[f64; 3],
    goal: &[f64; 3],
    look_at: [f64; 2],
    max_step: f64,
    max_turn: f64,
) -> [f64; 3] {
    let moved = step_base_target(from, &[goal[0], goal[1], from[2]], max_step, 0.0);
    let bearing = |p: &[f64; 3]| (look_at[1] - p[1]).atan2(look_at[0] - p[0]);
    let offset = arm::joints::wrap_angle(goal[2] - bearing(goal));
    let there = moved[0] == goal[0] && moved[1] == goal[1];
    let heading = if there {
        goal[2]
    } else {
        from[2] + arm::joints::wrap_angle(bearing(&moved) + offset - from[2])
    };
    step_base_target(
        from,
        &[moved[0], moved[1], heading],
        f64::INFINITY,
        max_turn,
    )
}
