//! Phone motion to robot targets, without I/O (TidyBot++'s teleoperation): while the operator's thumb is
//! down (the clutch), the phone's motion since the thumb went down is applied 1:1 to the target it grabbed,
//! in arm mode to the tool pose (in the arm's base_link), in base mode to the base pose (in odom). Lifting
//! the thumb freezes the targets, so the operator can re-grip without moving the robot.
//!
//! Phones report poses in WebXR's `local` space (x right, y up, z toward the operator); the robot's frames
//! have x forward, y left, z up. The operator stands behind the robot looking along its x axis, so the
//! phone's forward (-z) is the robot's +x and its right (+x) the robot's -y.
//!
//! While the base moves, the arm target is re-expressed in the moving base frame so the hand stays where it
//! was in the world (the arm is mounted on the base's centre axis).

use urdf::kinematics::na::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};
use urdf::Pose;

/// Which target the phone moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    Arm,
    Base,
}

/// A phone pose in WebXR's `local` reference space (metres; quaternion x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DevicePose {
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

/// The targets the operator is steering.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Targets {
    /// x, y, theta in odom.
    pub base: [f64; 3],
    /// Tool frame in the arm's base_link.
    pub tool: Pose,
    pub gripper: f64,
}

/// What the clutch was holding when the thumb went down.
#[derive(Debug, Clone, Copy)]
struct Grip {
    mode: Mode,
    device: DevicePose,
    targets: Targets,
    /// The measured base pose then (the frame `targets.tool` is expressed in).
    base: [f64; 3],
}

/// The arm target held fixed in the world: a tool pose in base_link as of a measured base pose.
#[derive(Debug, Clone, Copy)]
struct Anchor {
    tool: Pose,
    base: [f64; 3],
}

#[derive(Debug, Clone, Default)]
pub struct Clutch {
    grip: Option<Grip>,
    anchor: Option<Anchor>,
}

/// The rotation taking WebXR `local` axes to the robot's (x forward, y left, z up).
fn device_to_robot() -> Rotation3<f64> {
    // Rows of the matrix; its columns are where the device's x, y, z axes point in robot coordinates.
    Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 0.0, -1.0, //
        -1.0, 0.0, 0.0, //
        0.0, 1.0, 0.0,
    ))
}

fn unit(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]))
}

fn array(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let q = if q.w < 0.0 {
        -q.into_inner()
    } else {
        q.into_inner()
    };
    [q.i, q.j, q.k, q.w]
}

impl Clutch {
    pub fn engaged(&self) -> bool {
        self.grip.is_some()
    }

    /// The targets for a phone sample: `clutch` is whether the thumb is down, `current` the targets the
    /// robot is holding now, `base_measured` where the base is. The arm target is kept fixed in the world
    /// (re-expressed at the measured base every sample), so the hand stays put while the base moves.
    pub fn update(
        &mut self,
        mode: Mode,
        clutch: bool,
        device: DevicePose,
        current: Targets,
        base_measured: [f64; 3],
    ) -> Targets {
        let anchor = *self.anchor.get_or_insert(Anchor {
            tool: current.tool,
            base: base_measured,
        });
        let current = Targets {
            tool: hand_stays_put(&anchor.tool, anchor.base, base_measured),
            ..current
        };
        let finite = device
            .position
            .iter()
            .chain(&device.orientation)
            .all(|v| v.is_finite());
        if !clutch || !finite {
            self.grip = None;
            return current;
        }
        // A new grip, or the operator switched mode mid-grip: start from here.
        let grip = match self.grip {
            Some(g) if g.mode == mode => g,
            _ => *self.grip.insert(Grip {
                mode,
                device,
                targets: current,
                base: base_measured,
            }),
        };
        let map = device_to_robot();
        let delta_p = map * (Vector3::from(device.position) - Vector3::from(grip.device.position));
        let delta_r = map
            * (unit(device.orientation) * unit(grip.device.orientation).inverse())
                .to_rotation_matrix()
            * map.inverse();
        let mut out = current;
        match mode {
            Mode::Arm => {
                // Phone motion in the base frame of the grip; held in the world from then on.
                let p = Vector3::from(grip.targets.tool.position) + delta_p;
                let r = UnitQuaternion::from_rotation_matrix(&delta_r)
                    * unit(grip.targets.tool.quaternion);
                let tool = Pose {
                    position: p.into(),
                    quaternion: array(&r),
                };
                self.anchor = Some(Anchor {
                    tool,
                    base: grip.base,
                });
                out.tool = hand_stays_put(&tool, grip.base, base_measured);
            }
            Mode::Base => {
                // The phone's motion in the base frame at the grip, turned into odom.
                let theta0 = grip.targets.base[2];
                let (s, c) = theta0.sin_cos();
                let (_, _, yaw) = delta_r.euler_angles();
                out.base = [
                    grip.targets.base[0] + c * delta_p.x - s * delta_p.y,
                    grip.targets.base[1] + s * delta_p.x + c * delta_p.y,
                    theta0 + yaw,
                ];
            }
        }
        out
    }
}

/// The tool target in the base frame at `base_now` that keeps the tool where `tool` put it in odom when the
/// base was at `base_then` (planar base motion; the arm sits on the base's centre axis).
pub fn hand_stays_put(tool: &Pose, base_then: [f64; 3], base_now: [f64; 3]) -> Pose {
    let (s0, c0) = base_then[2].sin_cos();
    let [px, py, pz] = tool.position;
    let world = [
        base_then[0] + c0 * px - s0 * py,
        base_then[1] + s0 * px + c0 * py,
    ];
    let (s1, c1) = base_now[2].sin_cos();
    let (dx, dy) = (world[0] - base_now[0], world[1] - base_now[1]);
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), base_then[2] - base_now[2]);
    Pose {
        position: [c1 * dx + s1 * dy, -s1 * dx + c1 * dy, pz],
        quaternion: array(&(turn * unit(tool.quaternion))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HOLD: [f64; 4] = [0.0, 0.0, 0.0, 1.0];

    fn targets() -> Targets {
        Targets {
            base: [0.0, 0.0, 0.0],
            tool: Pose {
                position: [0.5, 0.0, 0.3],
                quaternion: [1.0, 0.0, 0.0, 0.0],
            },
            gripper: 0.0,
        }
    }

    fn at(position: [f64; 3]) -> DevicePose {
        DevicePose {
            position,
            orientation: HOLD,
        }
    }

    #[test]
    fn motion_counts_only_while_the_thumb_is_down() {
        let mut c = Clutch::default();
        let t0 = targets();
        // Thumb down at one place, then 10 cm forward (WebXR -z) and 5 cm up (+y): the tool follows 1:1.
        let t = c.update(Mode::Arm, true, at([0.2, 1.0, -0.3]), t0, [0.0; 3]);
        assert_eq!(t, t0);
        let t = c.update(Mode::Arm, true, at([0.2, 1.05, -0.4]), t0, [0.0; 3]);
        let p = t.tool.position;
        assert!(
            (p[0] - 0.6).abs() < 1e-12 && p[1].abs() < 1e-12 && (p[2] - 0.35).abs() < 1e-12,
            "{p:?}"
        );
        // Thumb up: the phone moves, the target does not; down again: motion from the new grip only.
        let held = c.update(Mode::Arm, false, at([0.0, 0.0, 0.0]), t, [0.0; 3]);
        assert_eq!(held, t);
        c.update(Mode::Arm, true, at([0.0, 0.0, 0.0]), t, [0.0; 3]);
        let again = c.update(Mode::Arm, true, at([0.1, 0.0, 0.0]), t, [0.0; 3]);
        assert!(
            (again.tool.position[1] - (p[1] - 0.1)).abs() < 1e-12,
            "phone right is robot -y"
        );
    }

    #[test]
    fn turning_the_phone_turns_the_tool_and_the_base() {
        let mut c = Clutch::default();
        let t0 = targets();
        c.update(Mode::Base, true, at([0.0; 3]), t0, [0.0; 3]);
        // A quarter turn to the left about the phone's up axis (WebXR +y) is a quarter turn about robot +z.
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        let turned = DevicePose {
            position: [0.0; 3],
            orientation: array(&yaw),
        };
        let t = c.update(Mode::Base, true, turned, t0, [0.0; 3]);
        assert!(
            (t.base[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-9,
            "{:?}",
            t.base
        );
        let mut c = Clutch::default();
        c.update(Mode::Arm, true, at([0.0; 3]), t0, [0.0; 3]);
        let t = c.update(Mode::Arm, true, turned, t0, [0.0; 3]);
        let expected =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2)
                * unit(t0.tool.quaternion);
        assert!(unit(t.tool.quaternion).angle_to(&expected) < 1e-9);
    }

    #[test]
    fn the_hand_stays_put_while_the_base_moves() {
        let tool = targets().tool;
        // The base drives 0.2 m forward and turns 90 degrees: the tool, 0.5 m ahead of the old base, is now
        // 0.3 m ahead of the old heading, which is the new base's -y.
        let now = hand_stays_put(
            &tool,
            [0.0, 0.0, 0.0],
            [0.2, 0.0, std::f64::consts::FRAC_PI_2],
        );
        assert!(
            (now.position[0]).abs() < 1e-12 && (now.position[1] + 0.3).abs() < 1e-12,
            "{now:?}"
        );
        assert_eq!(now.position[2], 0.3);
        // Not moving the base changes nothing.
        let same = hand_stays_put(&tool, [1.0, 2.0, 0.5], [1.0, 2.0, 0.5]);
        assert!((same.position[0] - 0.5).abs() < 1e-12 && same.position[1].abs() < 1e-12);
        assert!(unit(same.quaternion).angle_to(&unit(tool.quaternion)) < 1e-12);
    }

    #[test]
    fn the_arm_target_stays_in_the_world_whatever_moves_the_base() {
        let mut c = Clutch::default();
        let t0 = targets();
        c.update(Mode::Base, false, at([0.0; 3]), t0, [0.0; 3]);
        // The base rolled 10 cm forward (still settling after a grip, or pushed): the tool target, 0.5 m
        // ahead of where the base was, is now 0.4 m ahead of it.
        let t = c.update(Mode::Base, false, at([0.0; 3]), t0, [0.1, 0.0, 0.0]);
        assert!((t.tool.position[0] - 0.4).abs() < 1e-12, "{:?}", t.tool);
        // An arm grip moves the target relative to the base at the grip, then holds it in the world.
        c.update(Mode::Arm, true, at([0.0; 3]), t, [0.1, 0.0, 0.0]);
        let t = c.update(Mode::Arm, true, at([0.0, 0.0, -0.05]), t, [0.1, 0.0, 0.0]);
        assert!((t.tool.position[0] - 0.45).abs() < 1e-12, "{:?}", t.tool);
        let t = c.update(Mode::Arm, false, at([0.0; 3]), t, [0.2, 0.0, 0.0]);
        assert!((t.tool.position[0] - 0.35).abs() < 1e-12, "{:?}", t.tool);
    }

    #[test]
    fn nan_from_the_phone_releases_the_clutch() {
        let mut c = Clutch::default();
        let t0 = targets();
        c.update(Mode::Arm, true, at([0.0; 3]), t0, [0.0; 3]);
        let t = c.update(Mode::Arm, true, at([f64::NAN, 0.0, 0.0]), t0, [0.0; 3]);
        assert_eq!(t, t0);
        assert!(!c.engaged());
    }
}
