//! The cameras see what a policy needs: the cube from the base camera at the start, from the wrist camera just
//! before the grasp, and its image moves when it moves.

use sim::expert::{Expert, Phase};
use sim::math::{Pose, Quat, Vec3};
use sim::render::palette::{is_bin_pixel, is_cube_pixel, is_finger_pixel};
use sim::stack::{InProcessStack, TICKS_PER_STEP};
use sim::world::{Camera, World};
use sim::Task;

#[test]
fn cube_is_visible_in_the_base_camera_at_episode_start() {
    for seed in 0..30 {
        let world = World::new(Task::CubeToBin, seed);
        let image = world.render(Camera::Base, 84, 84);
        let cube = image.count(is_cube_pixel);
        assert!(
            cube >= 2,
            "seed {seed}: {cube} cube pixels in the base camera"
        );
        assert!(
            image.count(is_bin_pixel) >= 4,
            "seed {seed}: no bin in view"
        );
    }
}

#[test]
fn cube_fills_the_wrist_camera_just_before_the_grasp() {
    for seed in 0..5 {
        let mut world = World::new(Task::LiftCube, seed);
        let mut expert = Expert::new(Task::LiftCube, seed);
        let mut stack = InProcessStack::new();
        let mut seen = None;
        for _ in 0..200 {
            let action = expert.act(&world);
            if expert.phase() == Phase::Close {
                seen = Some(world.render(Camera::Wrist, 84, 84));
                break;
            }
            for _ in 0..TICKS_PER_STEP {
                let command = stack.command(world.robot(), &action);
                world.step(&command);
            }
        }
        let image = seen.expect("the expert reaches the grasp");
        let cube = image.count(is_cube_pixel);
        assert!(
            cube >= 150,
            "seed {seed}: only {cube} cube pixels in the wrist camera"
        );
        assert!(
            image.count(is_finger_pixel) >= 20,
            "seed {seed}: fingers not in view"
        );
    }
}

#[test]
fn moving_the_cube_moves_it_in_the_image() {
    let mut world = World::new(Task::LiftCube, 3);
    let before = world
        .render(Camera::Base, 84, 84)
        .centroid(is_cube_pixel)
        .expect("cube in view");
    let cube = world.cube_pose();
    // 10 cm to the robot's left (+y in odom, the robot faces +x): the cube goes left in the image.
    world.place_cube(Pose::from_parts(
        cube.translation + Vec3::new(0.0, 0.10, 0.0),
        Quat::IDENTITY,
    ));
    for _ in 0..20 {
        let hold = sim::robot::LowLevelCommand::hold(world.robot());
        world.step(&hold);
    }
    let after = world
        .render(Camera::Base, 84, 84)
        .centroid(is_cube_pixel)
        .expect("cube still in view");
    assert!(after.0 < before.0 - 3.0, "centroid {before:?} -> {after:?}");
}

#[test]
fn any_image_size_renders() {
    let world = World::new(Task::CubeToBin, 0);
    let image = world.render(Camera::Base, 320, 240);
    assert_eq!(
        (image.width, image.height, image.rgb.len()),
        (320, 240, 320 * 240 * 3)
    );
    assert!(image.count(is_cube_pixel) > 4);
}

/// Bin pixels in the base camera at the expert's first grasp and at every step of its carries, for a
/// `cube_to_bin` seed: what a policy that sees two frames has to find the bin by.
fn bin_in_view_while_picking_and_carrying(seed: u64) -> (usize, Vec<usize>) {
    let mut world = World::new(Task::CubeToBin, seed);
    let mut expert = Expert::new(Task::CubeToBin, seed);
    let mut stack = InProcessStack::new();
    let (mut at_grasp, mut carrying) = (None, Vec::new());
    while !world.done() && !world.success() {
        let action = expert.act(&world);
        let phase = expert.phase();
        if (phase == Phase::Close && at_grasp.is_none()) || phase == Phase::Carry {
            let bin = world.render(Camera::Base, 84, 84).count(is_bin_pixel);
            match phase {
                Phase::Close => at_grasp = Some(bin),
                _ => carrying.push(bin),
            }
        }
        for _ in 0..TICKS_PER_STEP {
            let command = stack.command(world.robot(), &action);
            world.step(&command);
        }
    }
    (at_grasp.expect("the expert grasps"), carrying)
}

#[test]
fn the_expert_keeps_the_bin_in_the_base_camera_while_it_picks_and_carries() {
    // The policy sees its last two frames: a bin that leaves the view on the way to the cube has to be found
    // again during the carry from nothing (92 of 100 demonstrations grasped with the bin out of view before
    // the expert chose its stand-off to keep it there, docs/results.md).
    let (mut grasps_seeing, mut carry_steps, mut carry_seeing) = (0, 0, 0);
    let seeds = 0..30;
    for seed in seeds.clone() {
        let (at_grasp, carrying) = bin_in_view_while_picking_and_carrying(seed);
        grasps_seeing += usize::from(at_grasp >= 4);
        carry_steps += carrying.len();
        carry_seeing += carrying.iter().filter(|&&n| n >= 4).count();
    }
    let n = seeds.count();
    assert!(
        grasps_seeing * 10 >= n * 9,
        "the bin in view at {grasps_seeing} of {n} grasps"
    );
    assert!(
        carry_seeing * 100 >= carry_steps * 95,
        "the bin in view at {carry_seeing} of {carry_steps} carry steps"
    );
}
