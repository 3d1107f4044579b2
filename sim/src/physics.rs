//! The objects: floor, table and bin as fixed bodies, the cube as a rapier3d dynamic body, the robot's base as a
//! kinematic body that can push things. Grasping is a kinematic attach (the issue allows it): a closed grasp
//! carries the cube rigidly with the hand, and opening the hand hands the cube back to the dynamics with the
//! hand's velocity, so it falls and settles.

use rapier3d::prelude::*;

use crate::math::{planar_pose, Pose, Vec3};
use crate::scene::{props, Placement, SceneSpec};

/// Longest physics step (s): a control tick is split into equal steps no longer than this.
pub const PHYSICS_DT: f64 = 0.005;

/// Half-extents of the base's collision box and the height of its centre.
const BASE_HALF: [f32; 3] = [0.24, 0.24, 0.16];

pub struct Physics {
    world: PhysicsWorld,
    cube: RigidBodyHandle,
    base: RigidBodyHandle,
    /// While grasped: the cube's pose in the tool frame.
    held: Option<Pose>,
}

/// A fixed box in the world.
fn fixed_box(world: &mut PhysicsWorld, pose: Pose, half: [f64; 3]) {
    world.insert(
        RigidBodyBuilder::fixed().pose(pose),
        ColliderBuilder::cuboid(half[0] as f32, half[1] as f32, half[2] as f32).friction(0.8),
    );
}

/// `offset` (in the placement's frame, metres) placed on the floor by `at`.
fn on_floor(at: &Placement, offset: [f64; 3]) -> Pose {
    let (s, c) = at.yaw.sin_cos();
    planar_pose(
        at.x + c * offset[0] - s * offset[1],
        at.y + s * offset[0] + c * offset[1],
        offset[2],
        at.yaw,
    )
}

impl Physics {
    pub fn new(spec: &SceneSpec) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = PHYSICS_DT as f32;
        // The floor: a thick slab whose top is z = 0.
        fixed_box(
            &mut world,
            planar_pose(0.0, 0.0, -0.5, 0.0),
            [50.0, 50.0, 0.5],
        );
        for (pose, half) in table_boxes(&spec.table)
            .into_iter()
            .chain(bin_boxes(&spec.bin))
        {
            fixed_box(&mut world, pose, half);
        }
        let h = props::CUBE_HALF as f32;
        let (cube, _) = world.insert(
            RigidBodyBuilder::dynamic()
                .pose(on_floor(&spec.cube, [0.0, 0.0, props::CUBE_HALF]))
                .ccd_enabled(true),
            // 5 cm wooden cube, about 80 g.
            ColliderBuilder::cuboid(h, h, h)
                .density(640.0)
                .friction(0.9)
                .restitution(0.05),
        );
        let (base, _) = world.insert(
            RigidBodyBuilder::kinematic_position_based().pose(planar_pose(
                0.0,
                0.0,
                BASE_HALF[2] as f64,
                0.0,
            )),
            ColliderBuilder::cuboid(BASE_HALF[0], BASE_HALF[1], BASE_HALF[2]),
        );
        Self {
            world,
            cube,
            base,
            held: None,
        }
    }

    pub fn cube_pose(&self) -> Pose {
        *self.world.bodies[self.cube].position()
    }

    pub fn cube_velocity(&self) -> Vec3 {
        self.world.bodies[self.cube].linvel()
    }

    pub fn is_holding(&self) -> bool {
        self.held.is_some()
    }

    /// Teleports the (free) cube; it falls and settles from there.
    pub fn set_cube_pose(&mut self, pose: Pose) {
        let body = &mut self.world.bodies[self.cube];
        body.set_position(pose, true);
        body.set_linvel(Vec3::ZERO, true);
        body.set_angvel(Vec3::ZERO, true);
    }

    /// Starts carrying the cube with the hand at `tool` (world frame), keeping their relative pose.
    pub fn attach(&mut self, tool: &Pose) {
        let relative = tool.inverse() * self.cube_pose();
        self.held = Some(relative);
        let body = &mut self.world.bodies[self.cube];
        body.set_body_type(RigidBodyType::KinematicPositionBased, true);
    }

    /// Lets go: the cube continues with `velocity` (the hand's) under gravity.
    pub fn release(&mut self, velocity: Vec3) {
        if self.held.take().is_some() {
            let body = &mut self.world.bodies[self.cube];
            body.set_body_type(RigidBodyType::Dynamic, true);
            body.set_linvel(velocity, true);
            body.set_angvel(Vec3::ZERO, true);
        }
    }

    /// Advances one physics step of `dt` with the hand at `tool` and the base at `base` (both world poses at
    /// the end of the step).
    pub fn step(&mut self, tool: &Pose, base: &[f64; 3], dt: f64) {
        self.world.integration_parameters.dt = dt as f32;
        if let Some(relative) = self.held {
            let target = *tool * relative;
            self.world.bodies[self.cube].set_next_kinematic_position(target);
        }
        self.world.bodies[self.base].set_next_kinematic_position(planar_pose(
            base[0],
            base[1],
            BASE_HALF[2] as f64,
            base[2],
        ));
        self.world.step();
    }
}

/// The table: top and four legs, (pose, half-extents).
pub fn table_boxes(table: &Placement) -> Vec<(Pose, [f64; 3])> {
    let [hx, hy] = props::TABLE_HALF;
    let top_z = props::TABLE_HEIGHT - props::TABLE_TOP / 2.0;
    let leg_h = (props::TABLE_HEIGHT - props::TABLE_TOP) / 2.0;
    let l = props::TABLE_LEG_HALF;
    let mut boxes = vec![(
        on_floor(table, [0.0, 0.0, top_z]),
        [hx, hy, props::TABLE_TOP / 2.0],
    )];
    for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
        boxes.push((
            on_floor(table, [sx * (hx - 2.0 * l), sy * (hy - 2.0 * l), leg_h]),
            [l, l, leg_h],
        ));
    }
    boxes
}

/// The bin: bottom and four walls, (pose, half-extents).
pub fn bin_boxes(bin: &Placement) -> Vec<(Pose, [f64; 3])> {
    let (h, t, height) = (props::BIN_HALF, props::BIN_WALL / 2.0, props::BIN_HEIGHT);
    vec![
        (on_floor(bin, [0.0, 0.0, t]), [h, h, t]),
        (
            on_floor(bin, [h - t, 0.0, height / 2.0]),
            [t, h, height / 2.0],
        ),
        (
            on_floor(bin, [-(h - t), 0.0, height / 2.0]),
            [t, h, height / 2.0],
        ),
        (
            on_floor(bin, [0.0, h - t, height / 2.0]),
            [h, t, height / 2.0],
        ),
        (
            on_floor(bin, [0.0, -(h - t), height / 2.0]),
            [h, t, height / 2.0],
        ),
    ]
}

/// Whether a point (world frame) lies inside the bin's walls, below its rim.
pub fn inside_bin(bin: &Placement, p: Vec3) -> bool {
    let local = on_floor(bin, [0.0; 3]).inverse_transform_point(p);
    let inner = (props::BIN_HALF - props::BIN_WALL) as f32;
    local.x.abs() < inner
        && local.y.abs() < inner
        && local.z < props::BIN_HEIGHT as f32
        && local.z > 0.0
}
