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

/// What the base camera shows of a `cube_to_bin` expert episode, as a policy that sees two frames must find
/// its way by: the cube at each step of the drive to it, the bin at the first grasp and each step of a carry.
#[derive(Default)]
struct InView {
    approach_steps: usize,
    cube_seen_approaching: usize,
    bin_seen_at_grasp: bool,
    carry_steps: usize,
    bin_seen_carrying: usize,
}

fn in_view_of_the_base_camera(seed: u64) -> InView {
    let mut world = World::new(Task::CubeToBin, seed);
    let mut expert = Expert::new(Task::CubeToBin, seed);
    let mut stack = InProcessStack::new();
    let (mut seen, mut grasped) = (InView::default(), false);
    while !world.done() && !world.success() {
        let action = expert.act(&world);
        let image = || world.render(Camera::Base, 84, 84);
        match expert.phase() {
            Phase::Approach => {
                seen.approach_steps += 1;
                seen.cube_seen_approaching += usize::from(image().count(is_cube_pixel) >= 2);
            }
            Phase::Close if !grasped => {
                grasped = true;
                seen.bin_seen_at_grasp = image().count(is_bin_pixel) >= 4;
            }
            Phase::Carry => {
                seen.carry_steps += 1;
                seen.bin_seen_carrying += usize::from(image().count(is_bin_pixel) >= 4);
            }
            _ => {}
        }
        for _ in 0..TICKS_PER_STEP {
            let command = stack.command(world.robot(), &action);
            world.step(&command);
        }
    }
    assert!(grasped, "seed {seed}: the expert grasps");
    seen
}

#[test]
fn the_expert_keeps_the_cube_in_view_on_its_way_and_the_bin_while_it_picks_and_carries() {
    // The policy sees its last two frames: a bin that leaves the view on the way to the cube has to be found
    // again during the carry from nothing (92 of 100 demonstrations grasped with the bin out of view before
    // the expert chose its stand-off to keep it there, docs/results.md), and a cube that leaves it while the
    // base turns toward that stand-off is lost the same way.
    let seeds = 0..30;
    let n = seeds.clone().count();
    let all: Vec<InView> = seeds.map(in_view_of_the_base_camera).collect();
    let sum = |f: fn(&InView) -> usize| all.iter().map(f).sum::<usize>();
    let (approach, cube_seen) = (sum(|v| v.approach_steps), sum(|v| v.cube_seen_approaching));
    assert_eq!(
        cube_seen, approach,
        "the cube in view at {cube_seen} of {approach} approach steps"
    );
    let grasps = sum(|v| usize::from(v.bin_seen_at_grasp));
    assert!(
        grasps * 10 >= n * 9,
        "the bin in view at {grasps} of {n} grasps"
    );
    let (carry, bin_seen) = (sum(|v| v.carry_steps), sum(|v| v.bin_seen_carrying));
    assert!(
        bin_seen * 100 >= carry * 95,
        "the bin in view at {bin_seen} of {carry} carry steps"
    );
}
