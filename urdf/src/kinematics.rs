//! The one boundary to `k`'s nalgebra 0.30: forward kinematics of the arm returned as plain arrays.

pub use k::nalgebra as na;

use crate::model::{ArmFrame, ModelError, RobotModel};

/// A rigid pose: position in metres, unit quaternion (x, y, z, w) with w >= 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub position: [f64; 3],
    pub quaternion: [f64; 4],
}

impl Pose {
    pub fn from_isometry(iso: &na::Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.into_inner();
        // q and -q are the same rotation; pick the hemisphere with w >= 0 so poses compare and print stably.
        let sign = if q.w < 0.0 { -1.0 } else { 1.0 };
        Pose {
            position: [t.x, t.y, t.z],
            quaternion: [sign * q.i, sign * q.j, sign * q.k, sign * q.w],
        }
    }

    pub fn to_isometry(&self) -> na::Isometry3<f64> {
        let [x, y, z, w] = self.quaternion;
        na::Isometry3::from_parts(
            na::Translation3::new(self.position[0], self.position[1], self.position[2]),
            na::UnitQuaternion::from_quaternion(na::Quaternion::new(w, x, y, z)),
        )
    }

    /// Angle of the rotation taking `self` to `other`, in radians.
    pub fn rotation_angle_to(&self, other: &Pose) -> f64 {
        let a = self.to_isometry().rotation;
        let b = other.to_isometry().rotation;
        a.angle_to(&b)
    }

    pub fn distance_to(&self, other: &Pose) -> f64 {
        let d: f64 = (0..3)
            .map(|i| (self.position[i] - other.position[i]).powi(2))
            .sum();
        d.sqrt()
    }
}

/// Forward kinematics of the Gen3 from its `base_link` to the flange or the 2F-85 TCP.
#[derive(Clone)]
pub struct ArmKinematics {
    chain: k::SerialChain<f64>,
    frame: ArmFrame,
}

impl ArmKinematics {
    pub fn new(model: &RobotModel, frame: ArmFrame) -> Result<Self, ModelError> {
        Ok(Self {
            chain: model.arm_chain(frame)?,
            frame,
        })
    }

    pub fn frame(&self) -> ArmFrame {
        self.frame
    }

    /// The underlying `k` chain (for IK and Jacobians, which live with the arm daemon).
    pub fn chain(&self) -> &k::SerialChain<f64> {
        &self.chain
    }

    /// Pose of the end frame in `base_link` for joint positions `q` (radians, joint_1 first). Joint limits are
    /// not checked here: FK is defined everywhere, and validating targets is the daemon's job.
    pub fn fk(&self, q: &[f64; 7]) -> Pose {
        self.chain.set_joint_positions_unchecked(q);
        Pose::from_isometry(&self.chain.end_transform())
    }
}
