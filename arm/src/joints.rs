//! Joint-space facts of the Gen3 that several parts share: limits, named postures, angle wrapping.

use urdf::{RobotModel, ARM_JOINTS};

/// Trajectory acceleration limits (rad/s^2): TidyBot++'s 240 deg/s^2 on joints 1-4 and 450 deg/s^2 on 5-7. The
/// URDF has no acceleration limits, so they live here.
pub const ACCELERATION_LIMITS: [f64; 7] = [4.1888, 4.1888, 4.1888, 4.1888, 7.854, 7.854, 7.854];

/// The arm's joint limits: position and velocity from the URDF, acceleration from [`ACCELERATION_LIMITS`].
#[derive(Debug, Clone, PartialEq)]
pub struct JointLimits {
    /// `None` for a continuous joint (1, 3, 5, 7 on the Gen3).
    pub position: [Option<(f64, f64)>; 7],
    pub velocity: [f64; 7],
    pub acceleration: [f64; 7],
}

impl JointLimits {
    /// Limits of the arm in `model`.
    pub fn from_model(model: &RobotModel) -> Result<Self, urdf::ModelError> {
        let joints = &model.urdf().joints;
        let mut position = [None; 7];
        let mut velocity = [0.0; 7];
        for (i, name) in ARM_JOINTS.iter().enumerate() {
            let joint = joints
                .iter()
                .find(|j| j.name == *name)
                .ok_or_else(|| urdf::ModelError::MissingLink((*name).to_string()))?;
            if matches!(joint.joint_type, urdf::urdf_rs::JointType::Revolute) {
                position[i] = Some((joint.limit.lower, joint.limit.upper));
            }
            velocity[i] = joint.limit.velocity;
        }
        Ok(Self {
            position,
            velocity,
            acceleration: ACCELERATION_LIMITS,
        })
    }

    /// The Gen3 of the stack's URDF.
    pub fn gen3() -> Self {
        // The embedded URDF is covered by tests; failing here is a build defect.
        Self::from_model(&RobotModel::tidybot()).expect("the embedded URDF names all arm joints")
    }

    pub fn is_continuous(&self, joint: usize) -> bool {
        self.position[joint].is_none()
    }

    /// Clamps revolute joints to their limits; continuous joints are returned unchanged.
    pub fn clamp(&self, q: &[f64; 7]) -> [f64; 7] {
        std::array::from_fn(|i| match self.position[i] {
            Some((lo, hi)) => q[i].clamp(lo, hi),
            None => q[i],
        })
    }

    /// Whether every revolute joint is within its limits (continuous joints always are).
    pub fn contains(&self, q: &[f64; 7]) -> bool {
        (0..7).all(|i| match self.position[i] {
            Some((lo, hi)) => (lo..=hi).contains(&q[i]),
            None => true,
        })
    }

    /// `q` with each continuous joint moved by whole turns to the value nearest `reference`, so a target never
    /// asks a continuous joint for a 2-pi detour.
    pub fn unwrap_near(&self, q: &[f64; 7], reference: &[f64; 7]) -> [f64; 7] {
        std::array::from_fn(|i| {
            if self.is_continuous(i) {
                reference[i] + wrap_angle(q[i] - reference[i])
            } else {
                q[i]
            }
        })
    }
}

/// Kinova's factory home posture (0, 15, 180, -130, 0, 55, 90 degrees): gripper forward, pointing down-ish.
pub const HOME: [f64; 7] = [
    0.0,
    0.261_799_39,
    std::f64::consts::PI,
    -2.268_928_03,
    0.0,
    0.959_931_09,
    std::f64::consts::FRAC_PI_2,
];

/// Kinova's retract posture (0, -20, 180, -146, 0, -50, 90 degrees): folded over the base.
pub const RETRACT: [f64; 7] = [
    0.0,
    -0.349_065_85,
    std::f64::consts::PI,
    -2.548_180_71,
    0.0,
    -0.872_664_63,
    std::f64::consts::FRAC_PI_2,
];

/// `angle` wrapped to (-pi, pi] (shared with the base, whose headings wrap the same way).
pub use motion::wrap_angle;

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn limits_come_from_the_urdf() {
        let limits = JointLimits::gen3();
        assert_eq!(limits.position[1], Some((-2.24, 2.24)));
        assert_eq!(limits.position[3], Some((-2.57, 2.57)));
        assert_eq!(limits.position[5], Some((-2.09, 2.09)));
        for i in [0, 2, 4, 6] {
            assert!(limits.is_continuous(i));
        }
        assert!((limits.velocity[0] - 1.3963).abs() < 1e-9);
        assert!((limits.velocity[6] - 1.2218).abs() < 1e-9);
    }

    #[test]
    fn unwrap_near_moves_only_continuous_joints() {
        let limits = JointLimits::gen3();
        let reference = [3.0, 0.0, -3.0, 0.0, 0.0, 0.0, 0.0];
        let q = [-3.0, 2.0, 3.0, -2.0, 7.0, 1.0, 0.0];
        let u = limits.unwrap_near(&q, &reference);
        assert!((u[0] - (-3.0 + 2.0 * PI)).abs() < 1e-12);
        assert!((u[2] - (3.0 - 2.0 * PI)).abs() < 1e-12);
        assert_eq!(u[1], 2.0);
        assert_eq!(u[3], -2.0);
        assert!((u[4] - (7.0 - 2.0 * PI)).abs() < 1e-12);
    }

    #[test]
    fn clamp_respects_revolute_limits() {
        let limits = JointLimits::gen3();
        let q = limits.clamp(&[10.0, 10.0, -10.0, -10.0, 0.0, 3.0, 0.0]);
        assert_eq!(q, [10.0, 2.24, -10.0, -2.57, 0.0, 2.09, 0.0]);
        assert!(limits.contains(&q));
        assert!(!limits.contains(&[0.0, 2.3, 0.0, 0.0, 0.0, 0.0, 0.0]));
    }
}
