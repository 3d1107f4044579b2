//! A small CPU rasteriser for the robot's cameras: boxes with flat Lambert shading over a checkered floor with
//! soft contact shadows. No GPU, no GL; deterministic (same inputs, same bytes) and a few hundred frames per
//! second at 84x84 on one core.

pub mod palette;
mod raster;

use crate::math::{Pose, Vec3};

pub use raster::render;

/// An 8-bit RGB image, rows top to bottom.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Image {
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 3 * (y * self.width + x) as usize;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// How many pixels satisfy `predicate` (tests and visibility checks count colours with it).
    pub fn count(&self, predicate: impl Fn([u8; 3]) -> bool) -> usize {
        self.rgb
            .chunks_exact(3)
            .filter(|p| predicate([p[0], p[1], p[2]]))
            .count()
    }

    /// Mean (x, y) of the pixels satisfying `predicate`, if any.
    pub fn centroid(&self, predicate: impl Fn([u8; 3]) -> bool) -> Option<(f64, f64)> {
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
        for (i, p) in self.rgb.chunks_exact(3).enumerate() {
            if predicate([p[0], p[1], p[2]]) {
                sx += (i as u32 % self.width) as f64;
                sy += (i as u32 / self.width) as f64;
                n += 1;
            }
        }
        (n > 0).then(|| (sx / n as f64, sy / n as f64))
    }
}

/// A pinhole camera: image size and vertical field of view (square pixels, principal point at the centre).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fov_y_deg: f64,
}

impl Intrinsics {
    /// Focal length in pixels (same for x and y).
    pub fn focal_px(&self) -> f64 {
        0.5 * self.height as f64 / (0.5 * self.fov_y_deg.to_radians()).tan()
    }
}

/// A solid box to draw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolidBox {
    pub pose: Pose,
    pub half: Vec3,
    pub colour: Vec3,
    /// Whether it darkens the floor below it (small objects near the floor: depth cues for the cube).
    pub casts_shadow: bool,
}

/// Everything a camera can see, besides the floor.
#[derive(Debug, Clone, Default)]
pub struct Drawables {
    pub boxes: Vec<SolidBox>,
}
