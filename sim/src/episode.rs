//! Running an episode of the scripted expert in-process: the world, the in-process stand-in for the daemons,
//! the expert at 10 Hz; both cameras rendered at every step when asked.

use crate::digest::EpisodeDigest;
use crate::expert::Expert;
use crate::render::Image;
use crate::scene::Task;
use crate::stack::{InProcessStack, TeleopCommand, TICKS_PER_STEP};
use crate::task::EpisodeMetrics;
use crate::world::{Camera, World};
use bus::layout::STATE_DIM;

/// One policy-rate step as a dataset or a contact sheet sees it.
pub struct StepRecord<'a> {
    pub step: usize,
    pub time_s: f64,
    /// Base then wrist, when rendering.
    pub images: Option<&'a [Image; 2]>,
    pub state: [f32; STATE_DIM],
    pub action: TeleopCommand,
}

#[derive(Debug, Clone, Copy)]
pub struct EpisodeOptions {
    /// Render both cameras at every step at this size.
    pub image_size: Option<(u32, u32)>,
}

impl Default for EpisodeOptions {
    fn default() -> Self {
        Self {
            image_size: Some(crate::world::POLICY_IMAGE),
        }
    }
}

#[derive(Debug, Clone)]
pub struct EpisodeOutcome {
    pub metrics: EpisodeMetrics,
    pub digest: String,
    pub steps: usize,
}

/// The 11-D observation state (`bus::layout::STATE_NAMES`): base pose, tool pose in the arm's base_link,
/// gripper.
pub fn observation_state(world: &World, stack: &InProcessStack) -> [f32; STATE_DIM] {
    let r = world.robot();
    let tool = stack.ik().fk(&r.joints);
    let p = tool.position;
    let q = tool.quaternion;
    [
        r.base_pose[0],
        r.base_pose[1],
        r.base_pose[2],
        p[0],
        p[1],
        p[2],
        q[0],
        q[1],
        q[2],
        q[3],
        r.gripper,
    ]
    .map(|v| v as f32)
}

/// Runs the expert on `task` with `seed` until success or the time limit; `on_step` sees every step.
pub fn run_expert_episode(
    task: Task,
    seed: u64,
    options: EpisodeOptions,
    mut on_step: impl FnMut(&StepRecord),
) -> EpisodeOutcome {
    let mut world = World::new(task, seed);
    let mut expert = Expert::new(task, seed);
    let mut stack = InProcessStack::new();
    let mut digest = EpisodeDigest::new();
    let mut step = 0;
    while !world.done() {
        let images = options
            .image_size
            .map(|(w, h)| Camera::ALL.map(|c| world.render(c, w, h)));
        if let Some(images) = &images {
            images.iter().for_each(|i| digest.add_image(i));
        }
        let action = expert.act(&world);
        on_step(&StepRecord {
            step,
            time_s: world.time_s(),
            images: images.as_ref(),
            state: observation_state(&world, &stack),
            action,
        });
        for _ in 0..TICKS_PER_STEP {
            let command = stack.command(world.robot(), &action);
            world.step(&command);
            digest.add_world(&world);
            if world.done() {
                break;
            }
        }
        step += 1;
    }
    EpisodeOutcome {
        metrics: world.metrics().clone(),
        digest: digest.hex(),
        steps: step,
    }
}
