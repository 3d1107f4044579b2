//! The rasteriser: floor by a ray per pixel (everything stands on it, so it is always behind), then boxes face
//! by face with a depth buffer, clipped at the near plane.

use super::{palette, Drawables, Image, Intrinsics, SolidBox};
use crate::math::{Pose, Vec3};

/// Closest distance drawn in front of the camera (metres).
const NEAR: f32 = 0.01;
/// Checker tile edge on the floor (metres).
const TILE: f32 = 0.5;
const AMBIENT: f32 = 0.42;

fn light_direction() -> Vec3 {
    Vec3::new(0.35, -0.25, 0.90).normalize()
}

struct Target {
    width: usize,
    height: usize,
    focal: f32,
    cx: f32,
    cy: f32,
    depth: Vec<f32>,
    colour: Vec<Vec3>,
}

/// Renders `scene` from a camera at `camera` (world pose of its optical frame: +z forward, +x right, +y down).
pub fn render(scene: &Drawables, camera: &Pose, intrinsics: &Intrinsics) -> Image {
    let (width, height) = (intrinsics.width as usize, intrinsics.height as usize);
    let mut target = Target {
        width,
        height,
        focal: intrinsics.focal_px() as f32,
        cx: 0.5 * width as f32,
        cy: 0.5 * height as f32,
        depth: vec![f32::INFINITY; width * height],
        colour: vec![palette::WALL; width * height],
    };
    target.floor(camera, scene);
    let world_to_camera = camera.inverse();
    for b in &scene.boxes {
        target.solid_box(&world_to_camera, b);
    }
    let rgb = target
        .colour
        .iter()
        .flat_map(|c| [c.x, c.y, c.z].map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8))
        .collect();
    Image {
        width: intrinsics.width,
        height: intrinsics.height,
        rgb,
    }
}

impl Target {
    /// The floor (z = 0) under a ray per pixel; above the horizon a wall colour that brightens upward.
    fn floor(&mut self, camera: &Pose, scene: &Drawables) {
        let origin = camera.translation;
        let shadows: Vec<(Vec3, f32)> = scene
            .boxes
            .iter()
            .filter(|b| b.casts_shadow && b.pose.translation.z > 0.0)
            .map(|b| (b.pose.translation, b.half.x.max(b.half.y) * 1.3))
            .collect();
        let floor_shade = AMBIENT + (1.0 - AMBIENT) * light_direction().z;
        for v in 0..self.height {
            for u in 0..self.width {
                let ray_camera = Vec3::new(
                    (u as f32 + 0.5 - self.cx) / self.focal,
                    (v as f32 + 0.5 - self.cy) / self.focal,
                    1.0,
                );
                let ray = camera.rotation * ray_camera;
                let i = v * self.width + u;
                if ray.z >= -1e-6 || origin.z <= 0.0 {
                    let up = (ray.z / ray.length()).clamp(0.0, 1.0);
                    self.colour[i] = palette::WALL * (0.85 + 0.15 * up);
                    continue;
                }
                // The ray's camera-frame z is 1, so the hit parameter is the depth along the optical axis.
                let t = -origin.z / ray.z;
                let p = origin + ray * t;
                let checker = ((p.x / TILE).floor() as i64 + (p.y / TILE).floor() as i64) & 1 == 0;
                let base = if checker {
                    palette::FLOOR_LIGHT
                } else {
                    palette::FLOOR_DARK
                };
                let mut shade = floor_shade;
                for (centre, radius) in &shadows {
                    let d = ((p.x - centre.x).powi(2) + (p.y - centre.y).powi(2)).sqrt();
                    // Softer and wider as the object rises: a contact shadow that reads as height.
                    let spread = radius + 0.3 * centre.z;
                    if d < spread {
                        let strength = 0.55 / (1.0 + 6.0 * centre.z);
                        shade *= 1.0 - strength * (1.0 - d / spread);
                    }
                }
                self.colour[i] = base * shade;
                self.depth[i] = t;
            }
        }
    }

    fn solid_box(&mut self, world_to_camera: &Pose, b: &SolidBox) {
        let to_camera = *world_to_camera * b.pose;
        let light = light_direction();
        for axis in 0..3 {
            for sign in [-1.0f32, 1.0] {
                let mut normal = Vec3::ZERO;
                normal[axis] = sign;
                let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
                let mut centre = Vec3::ZERO;
                centre[axis] = sign * b.half[axis];
                let face_centre = to_camera.transform_point(centre);
                let normal_camera = to_camera.rotation * normal;
                if face_centre.dot(normal_camera) >= 0.0 {
                    continue; // faces away from the camera
                }
                let corners: Vec<Vec3> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                    .iter()
                    .map(|&(s1, s2)| {
                        let mut p = centre;
                        p[a1] = s1 * b.half[a1];
                        p[a2] = s2 * b.half[a2];
                        to_camera.transform_point(p)
                    })
                    .collect();
                let lambert = (b.pose.rotation * normal).dot(light).max(0.0);
                let colour = b.colour * (AMBIENT + (1.0 - AMBIENT) * lambert);
                self.polygon(&clip_near(&corners), colour);
            }
        }
    }

    /// A convex polygon in camera coordinates (already in front of the near plane), as a triangle fan.
    fn polygon(&mut self, points: &[Vec3], colour: Vec3) {
        if points.len() < 3 {
            return;
        }
        let projected: Vec<[f32; 3]> = points
            .iter()
            .map(|p| {
                [
                    self.focal * p.x / p.z + self.cx,
                    self.focal * p.y / p.z + self.cy,
                    1.0 / p.z,
                ]
            })
            .collect();
        for k in 1..projected.len() - 1 {
            self.triangle(projected[0], projected[k], projected[k + 1], colour);
        }
    }

    /// Fills a screen-space triangle (x, y, 1/z per vertex) at pixel centres, depth-tested.
    fn triangle(&mut self, a: [f32; 3], b: [f32; 3], c: [f32; 3], colour: Vec3) {
        let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        if area.abs() < 1e-12 {
            return;
        }
        let min_x = a[0].min(b[0]).min(c[0]).floor().max(0.0) as usize;
        let max_x = (a[0].max(b[0]).max(c[0]).ceil() as isize).min(self.width as isize - 1);
        let min_y = a[1].min(b[1]).min(c[1]).floor().max(0.0) as usize;
        let max_y = (a[1].max(b[1]).max(c[1]).ceil() as isize).min(self.height as isize - 1);
        if max_x < 0 || max_y < 0 {
            return;
        }
        let inv_area = 1.0 / area;
        let edge = |p: [f32; 3], q: [f32; 3], x: f32, y: f32| {
            (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0])
        };
        for y in min_y..=max_y as usize {
            let py = y as f32 + 0.5;
            for x in min_x..=max_x as usize {
                let px = x as f32 + 0.5;
                let w0 = edge(b, c, px, py) * inv_area;
                let w1 = edge(c, a, px, py) * inv_area;
                let w2 = edge(a, b, px, py) * inv_area;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let inv_z = w0 * a[2] + w1 * b[2] + w2 * c[2];
                let depth = 1.0 / inv_z;
                let i = y * self.width + x;
                if depth < self.depth[i] {
                    self.depth[i] = depth;
                    self.colour[i] = colour;
                }
            }
        }
    }
}

/// Sutherland-Hodgman against the near plane z = NEAR.
fn clip_near(points: &[Vec3]) -> Vec<Vec3> {
    let mut out = Vec::with_capacity(points.len() + 2);
    for (i, &p) in points.iter().enumerate() {
        let q = points[(i + 1) % points.len()];
        let (p_in, q_in) = (p.z >= NEAR, q.z >= NEAR);
        if p_in {
            out.push(p);
        }
        if p_in != q_in {
            let t = (NEAR - p.z) / (q.z - p.z);
            out.push(p + (q - p) * t);
        }
    }
    out
}
