//! Running an episode of the scripted expert in-process: the world, the in-process stand-in for the daemons,
//! the expert at 10 Hz; both cameras rendered at every step when asked.

use std::collections::VecDeque;

use crate::digest::EpisodeDigest;
use crate::disturbance::{Disturbance, DisturbanceProcess};
use crate::expert::Expert;
use crate::render::Image;
use crate::robot::RobotState;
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
    /// The simulated robot itself (joints, base pose, gripper), for recordings that draw it.
    pub robot: &'a RobotState,
}

#[derive(Debug, Clone, Copy)]
pub struct EpisodeOptions {
    /// Render both cameras at every step at this size.
    pub image_size: Option<(u32, u32)>,
    /// Keep stepping this long after the task succeeds (0: stop at success, as evaluation does). A
    /// demonstration cut at the judge's threshold ends mid-motion (lift_cube's at 10 cm of a 14-19 cm lift),
    /// and a policy trained on it learns to stop at the threshold, often just short of it.
    pub after_success_s: f64,
    /// Control ticks a step's command waits before it takes effect (0: at once, as the stand-in always ran).
    /// Over the bus a command takes [`BUS_COMMAND_DELAY_TICKS`]; this puts the same delay into one process.
    pub command_delay_ticks: usize,
    /// Seeded pushes of the executed commands (`disturbance`); what `on_step` sees and a dataset records is
    /// the source's own command. None: the commands execute as given.
    pub disturbance: Option<Disturbance>,
}

/// How many control ticks after its frame a policy action reaches the simulated robot over the lock-stepped
/// bus: the executor plays a frame's action on the tick after it (so the chunk computed from that frame is
/// in), and the daemons apply a command at their first report stamped after it (`bus::lockstep`).
pub const BUS_COMMAND_DELAY_TICKS: usize = 2;

impl Default for EpisodeOptions {
    fn default() -> Self {
        Self {
            image_size: Some(crate::world::POLICY_IMAGE),
            after_success_s: 0.0,
            command_delay_ticks: 0,
            disturbance: None,
        }
    }
}

impl EpisodeOptions {
    /// Without images (the dynamics are the same), stopping at success.
    pub fn states_only() -> Self {
        Self {
            image_size: None,
            ..Self::default()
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
    on_step: impl FnMut(&StepRecord),
) -> EpisodeOutcome {
    let mut expert = Expert::new(task, seed);
    run_episode(
        task,
        seed,
        options,
        |world, _| Some(expert.act(world)),
        on_step,
    )
}

/// What a command source sees at a step: the rendered cameras (when rendering) and the observation state.
pub struct Observation<'a> {
    pub step: usize,
    pub time_s: f64,
    pub images: Option<&'a [Image; 2]>,
    pub state: [f32; STATE_DIM],
}

/// Runs an episode of `task` with `seed` driven by `source` at the policy rate (10 Hz) until success or the
/// time limit. `source` sees the world (the scripted expert is privileged) and the observation, and returns
/// the step's command, or None to keep the previous one (the robot starts holding its initial pose).
/// `on_step` sees every step with the command given at it (in force from `options.command_delay_ticks` on,
/// pushed by `options.disturbance` when there is one).
pub fn run_episode(
    task: Task,
    seed: u64,
    options: EpisodeOptions,
    mut source: impl FnMut(&World, &Observation) -> Option<TeleopCommand>,
    mut on_step: impl FnMut(&StepRecord),
) -> EpisodeOutcome {
    let mut world = World::new(task, seed);
    let mut stack = InProcessStack::new();
    let mut digest = EpisodeDigest::new();
    let mut step = 0;
    let mut command: Option<TeleopCommand> = None;
    // Commands on their way to the robot (the tick each takes effect), and the one in force.
    let mut in_flight: VecDeque<(usize, TeleopCommand)> = VecDeque::new();
    let mut in_force = stack.holding(world.robot());
    let mut tick = 0;
    let mut disturbance = options
        .disturbance
        .map(|d| DisturbanceProcess::new(d, seed));
    let over = |world: &World| match world.metrics().success_time_s {
        Some(t) => world.time_s() >= t + options.after_success_s - 1e-9,
        None => world.done(),
    };
    while !over(&world) {
        let images = options
            .image_size
            .map(|(w, h)| Camera::ALL.map(|c| world.render(c, w, h)));
        if let Some(images) = &images {
            images.iter().for_each(|i| digest.add_image(i));
        }
        let observation = Observation {
            step,
            time_s: world.time_s(),
            images: images.as_ref(),
            state: observation_state(&world, &stack),
        };
        if let Some(c) = source(&world, &observation) {
            command = Some(c);
        }
        let action = *command.get_or_insert_with(|| stack.holding(world.robot()));
        on_step(&StepRecord {
            step,
            time_s: observation.time_s,
            images: observation.images,
            state: observation.state,
            action,
            robot: world.robot(),
        });
        let executed = match &mut disturbance {
            Some(d) => d.apply(&action, bus::layout::POLICY_DT),
            None => action,
        };
        in_flight.push_back((tick + options.command_delay_ticks, executed));
        for _ in 0..TICKS_PER_STEP {
            while let Some(&(due, arrived)) = in_flight.front() {
                if due > tick {
                    break;
                }
                in_force = arrived;
                in_flight.pop_front();
            }
            let low_level = stack.command(world.robot(), &in_force);
            world.step(&low_level);
            digest.add_world(&world);
            tick += 1;
            if over(&world) {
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
