//! Colours of everything the cameras see (linear 0..1 RGB before shading). Each object class has its own hue so
//! a policy (and a test) can tell them apart: the cube is the only red thing, the bin the only blue one.

use crate::math::Vec3;

pub const CUBE: Vec3 = Vec3::new(0.86, 0.12, 0.10);
pub const BIN: Vec3 = Vec3::new(0.12, 0.32, 0.86);
pub const TABLE: Vec3 = Vec3::new(0.62, 0.42, 0.22);
pub const FLOOR_LIGHT: Vec3 = Vec3::new(0.66, 0.64, 0.60);
pub const FLOOR_DARK: Vec3 = Vec3::new(0.54, 0.52, 0.49);
pub const WALL: Vec3 = Vec3::new(0.80, 0.84, 0.88);
pub const BASE_BODY: Vec3 = Vec3::new(0.28, 0.30, 0.34);
pub const BUMPER: Vec3 = Vec3::new(0.08, 0.08, 0.08);
pub const ARM: Vec3 = Vec3::new(0.80, 0.80, 0.82);
pub const GRIPPER_PALM: Vec3 = Vec3::new(0.22, 0.22, 0.24);
/// The 2F-85's fingers, what the wrist camera sees of the robot: a green unlike anything else in the scene.
pub const FINGERS: Vec3 = Vec3::new(0.24, 0.56, 0.28);

/// Whether an 8-bit pixel is the cube's red under any of the renderer's shading (lit, shadowed, side faces).
pub fn is_cube_pixel(p: [u8; 3]) -> bool {
    let [r, g, b] = p.map(f32::from);
    r > 40.0 && g < 0.35 * r && b < 0.35 * r
}

/// Whether an 8-bit pixel is the bin's blue.
pub fn is_bin_pixel(p: [u8; 3]) -> bool {
    let [r, g, b] = p.map(f32::from);
    b > 40.0 && r < 0.45 * b && g < 0.6 * b
}

/// Whether an 8-bit pixel is a finger's green.
pub fn is_finger_pixel(p: [u8; 3]) -> bool {
    let [r, g, b] = p.map(f32::from);
    g > 25.0 && r < 0.7 * g && b < 0.7 * g
}
