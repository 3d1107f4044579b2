//! A SHA-256 over everything an episode produced (robot states, object poses, images), so two runs can be
//! compared bit for bit with one string.

use sha2::{Digest as _, Sha256};

use crate::render::Image;
use crate::world::World;

#[derive(Default, Clone)]
pub struct EpisodeDigest {
    hasher: Sha256,
}

impl EpisodeDigest {
    pub fn new() -> Self {
        Self::default()
    }

    /// The robot's full state and the cube's pose, as their exact bits.
    pub fn add_world(&mut self, world: &World) {
        let r = world.robot();
        for v in r
            .base_pose
            .iter()
            .chain(&r.base_velocity)
            .chain(&r.joints)
            .chain(&r.joint_velocities)
            .chain([&r.gripper])
        {
            self.hasher.update(v.to_le_bytes());
        }
        let cube = world.cube_pose();
        for v in cube
            .translation
            .to_array()
            .iter()
            .chain(&cube.rotation.to_array())
        {
            self.hasher.update(v.to_le_bytes());
        }
    }

    pub fn add_image(&mut self, image: &Image) {
        self.hasher.update(image.width.to_le_bytes());
        self.hasher.update(image.height.to_le_bytes());
        self.hasher.update(&image.rgb);
    }

    /// Numbers as their exact bits (states received over the bus).
    pub fn add_values(&mut self, values: &[f64]) {
        for v in values {
            self.hasher.update(v.to_le_bytes());
        }
    }

    /// Folds another episode's digest in (for a digest over many episodes).
    pub fn add_digest(&mut self, hex: &str) {
        self.hasher.update(hex.as_bytes());
    }

    pub fn hex(&self) -> String {
        self.hasher
            .clone()
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }
}
