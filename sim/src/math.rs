//! The simulator's math types: glam (through rapier) in `f32` for the world and rendering; `k`'s nalgebra in
//! `f64` only at the boundary to the robot model, converted here.

pub use rapier3d::glamx::glam::{Quat, Vec3};
pub use rapier3d::math::Pose;
use urdf::kinematics::na;

/// A `k`/nalgebra isometry as a rapier/glam pose.
pub fn pose_from_na(iso: &na::Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.into_inner();
    Pose::from_parts(
        Vec3::new(t.x as f32, t.y as f32, t.z as f32),
        Quat::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

/// A pose on the floor plane: position (x, y, z) and a yaw about +z.
pub fn planar_pose(x: f64, y: f64, z: f64, yaw: f64) -> Pose {
    Pose::from_parts(
        Vec3::new(x as f32, y as f32, z as f32),
        Quat::from_rotation_z(yaw as f32),
    )
}

/// The yaw (rotation about +z) of a pose's x axis, radians.
pub fn yaw_of(pose: &Pose) -> f64 {
    let x = pose.rotation * Vec3::X;
    (x.y as f64).atan2(x.x as f64)
}

/// `urdf::Pose` (f64, xyzw quaternion) as a rapier pose.
pub fn pose_from_urdf(p: &urdf::Pose) -> Pose {
    let [x, y, z, w] = p.quaternion;
    Pose::from_parts(
        Vec3::new(
            p.position[0] as f32,
            p.position[1] as f32,
            p.position[2] as f32,
        ),
        Quat::from_xyzw(x as f32, y as f32, z as f32, w as f32).normalize(),
    )
}

/// A rapier pose as a `urdf::Pose` (w >= 0).
pub fn pose_to_urdf(p: &Pose) -> urdf::Pose {
    let q = p.rotation;
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    urdf::Pose {
        position: [
            p.translation.x as f64,
            p.translation.y as f64,
            p.translation.z as f64,
        ],
        quaternion: [
            (s * q.x) as f64,
            (s * q.y) as f64,
            (s * q.z) as f64,
            (s * q.w) as f64,
        ],
    }
}
