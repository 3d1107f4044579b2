//! `sim serve`: the simulator as a process on the bus, standing in for the hardware.
//!
//! - Drivers' far side: `<robot>/hw/base/cmd` (BaseCommand, MODE_VELOCITY: body twist) and `<robot>/hw/arm/cmd`
//!   (ArmCommand, MODE_JOINTS: joint targets + gripper) in; `<robot>/hw/base/state` (BaseState) and
//!   `<robot>/hw/arm/state` (ArmState) out at the control rate.
//! - Cameras: `<robot>/camera/{base,wrist}/image` (sensor_msgs/Image rgb8) at the camera rate.
//! - Queryables: `<robot>/sim/reset` (SimReset -> SimEpisode) and `<robot>/sim/judge` (-> SimEpisode).
//! - Time: real time on the wall clock (default), or simulated time published on `<robot>/sim/clock`, as fast
//!   as the machine goes, optionally lock-stepped with named clients so results do not depend on load.
//!
//! Like real motor controllers, a base velocity command older than `command_timeout` is dropped (the base
//! brakes); joint targets are positions and stay.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use bus::liveliness::AliveWatch;
use bus::msg::geometry_msgs::Pose as PoseMsg;
use bus::msg::sensor_msgs::Image as ImageMsg;
use bus::msg::tidybot_msgs::{
    ArmCommand, ArmState, BaseCommand, BaseState, SimAck, SimEpisode, SimReset, SimTick,
};
use bus::msg::Header;
use bus::service::Service;
use bus::{Camera, Delivery, ManualClock, Node, Publisher, Qos, SessionConfig, Subscriber, Time};
use safety::StatusReporter;

use crate::robot::{stream_velocity, LowLevelCommand};
use crate::scene::Task;
use crate::world::{World, CONTROL_DT};

mod background;
pub use background::BackgroundServer;

/// How the simulator keeps time.
#[derive(Debug, Clone, PartialEq)]
pub enum Timing {
    /// One control tick per 10 ms of wall time; stamps from the wall clock.
    RealTime,
    /// Simulated time from zero, ticks as fast as possible, `<robot>/sim/clock` published every tick. Each
    /// client named in `lockstep` that is alive must answer a tick's state with a command stamped at or after
    /// it before the next tick (or `lockstep_timeout` of wall time passes).
    Simulated {
        lockstep: Vec<String>,
        lockstep_timeout: Duration,
    },
}

#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub task: Task,
    pub seed: u64,
    pub timing: Timing,
    pub camera_hz: f64,
    pub image_size: (u32, u32),
    pub command_timeout: Duration,
    /// Control period (s): hardware feedback goes out and commands are applied once per period.
    pub control_dt: f64,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            task: Task::CubeToBin,
            seed: 0,
            timing: Timing::RealTime,
            camera_hz: 10.0,
            image_size: crate::world::POLICY_IMAGE,
            command_timeout: Duration::from_millis(250),
            control_dt: CONTROL_DT,
        }
    }
}

/// Name of the simulator's node (`<robot>/alive/sim`, `<robot>/status/sim`).
pub const NODE_NAME: &str = "sim";

/// A command and the simulated time it arrived.
struct Held<C> {
    command: C,
    at_s: f64,
}

pub struct SimServer {
    node: Node,
    config: ServerConfig,
    world: World,
    clock: Option<ManualClock>,
    /// Simulated seconds since the server started (monotone across resets, unlike the episode's time).
    elapsed_s: f64,
    /// Control ticks since the last reset (cameras fire on multiples of their period from there).
    tick: u64,
    /// Resets so far.
    episode: u32,
    /// When the last reset happened: hardware commands stamped at or before it answer the old scene.
    reset_at: Option<Time>,
    base_cmd: Subscriber<BaseCommand>,
    arm_cmd: Subscriber<ArmCommand>,
    base_state: Publisher<BaseState>,
    arm_state: Publisher<ArmState>,
    images: [Publisher<ImageMsg>; 2],
    sim_clock: Publisher<SimTick>,
    acks: Subscriber<SimAck>,
    status: StatusReporter,
    reset: Service<SimReset, SimEpisode>,
    judge: Service<SimReset, SimEpisode>,
    alive: AliveWatch,
    _token: bus::liveliness::AliveToken,
    base_held: Option<Held<BaseCommand>>,
    arm_held: Option<Held<ArmCommand>>,
    /// How fast the held arm targets were moving when the newest arrived (rad/s): the servos' feedforward.
    arm_target_velocity: [f64; 7],
    /// Newest command stamp seen from each lock-stepped client.
    answered: std::collections::BTreeMap<String, Time>,
}

fn episode_reply(world: &World, stamp: Time) -> SimEpisode {
    let m = world.metrics();
    SimEpisode {
        header: Header::new(stamp, "odom"),
        task: m.task.name().to_string(),
        seed: m.seed,
        success: m.success,
        timed_out: m.timed_out,
        elapsed_s: m.elapsed_s,
        success_time_s: m.success_time_s.unwrap_or(-1.0),
        base_distance_m: m.base_distance_m,
        max_cube_lift_m: m.max_cube_lift_m,
        grasps: m.grasps,
        releases: m.releases,
        cube_position: m.cube_final,
    }
}

impl SimServer {
    pub fn new(session: &SessionConfig, config: ServerConfig) -> Result<Self> {
        let mut node = Node::open(NODE_NAME, session).context("opening the bus session")?;
        let clock = match config.timing {
            Timing::RealTime => None,
            Timing::Simulated { .. } => Some(ManualClock::starting_at(Time::ZERO)),
        };
        if let Some(clock) = &clock {
            node = node.with_clock(Arc::new(clock.clone()));
        }
        let keys = node.keys().clone();
        let hw = |part: &str, topic: &str| keys.hw(part, topic);
        // A lock-stepped client counts every frame, so frames must not be dropped under load.
        let lockstepped = matches!(
            &config.timing,
            Timing::Simulated { lockstep, .. } if !lockstep.is_empty()
        );
        let image_qos = match lockstepped {
            true => Qos::SENSOR_RELIABLE,
            false => Qos::SENSOR,
        };
        let server = Self {
            base_cmd: node.subscriber(&hw("base", "cmd")?, Delivery::Fifo(64))?,
            arm_cmd: node.subscriber(&hw("arm", "cmd")?, Delivery::Fifo(64))?,
            base_state: node
                .publisher::<BaseState>(&hw("base", "state")?, Qos::state_stream(lockstepped))?
                .with_frame_id("odom"),
            arm_state: node
                .publisher::<ArmState>(&hw("arm", "state")?, Qos::state_stream(lockstepped))?
                .with_frame_id("base_link"),
            images: [
                node.publisher::<ImageMsg>(&keys.camera_image(Camera::Base), image_qos)?
                    .with_frame_id(urdf::links::BASE_CAMERA),
                node.publisher::<ImageMsg>(&keys.camera_image(Camera::Wrist), image_qos)?
                    .with_frame_id(urdf::links::WRIST_CAMERA),
            ],
            sim_clock: node.publisher::<SimTick>(&keys.sim_clock(), Qos::CLOCK)?,
            acks: node.subscriber(&keys.sim_ack(), Delivery::Fifo(4096))?,
            status: StatusReporter::new(&node, 1.0)?,
            reset: node.service(&keys.sim_reset())?,
            judge: node.service(&keys.sim_judge())?,
            alive: node.watch_alive()?,
            _token: node.declare_alive()?,
            world: World::new(config.task, config.seed),
            clock,
            elapsed_s: 0.0,
            tick: 0,
            episode: 0,
            reset_at: None,
            base_held: None,
            arm_held: None,
            arm_target_velocity: [0.0; 7],
            answered: Default::default(),
            node,
            config,
        };
        Ok(server)
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// Runs until `stop` is set.
    pub fn run(&mut self, stop: &AtomicBool) -> Result<()> {
        let start = Instant::now();
        let mut ticks_since_start = 0u64;
        while !stop.load(Ordering::Relaxed) {
            self.tick()?;
            ticks_since_start += 1;
            if self.config.timing == Timing::RealTime {
                let due = start
                    + Duration::from_secs_f64(ticks_since_start as f64 * self.config.control_dt);
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
            }
        }
        Ok(())
    }

    fn now(&self) -> Time {
        self.node.clock().now()
    }

    /// One control tick: take commands and requests, step the world, publish what the hardware would.
    pub fn tick(&mut self) -> Result<()> {
        self.take_commands();
        self.serve_requests()?;
        let command = self.low_level_command();
        let dt = self.config.control_dt;
        self.world.step_for(&command, dt);
        self.tick += 1;
        self.elapsed_s += dt;
        if let Some(clock) = &self.clock {
            clock.set(Time::from_nanos((self.elapsed_s * 1e9).round() as i64));
        }
        self.publish_state()?;
        // No cameras at a rate of 0: `camera run` is the robot's cameras (drivers in the simulator's place).
        let every = (1.0 / (self.config.camera_hz.max(0.1) * dt))
            .round()
            .max(1.0) as u64;
        if self.config.camera_hz > 0.0 && self.tick % every == 0 {
            self.publish_images()?;
        }
        if let Timing::Simulated {
            lockstep,
            lockstep_timeout,
        } = &self.config.timing
        {
            let tick = SimTick {
                header: Header::new(self.now(), "sim"),
                tick: self.tick,
                dt,
                lockstep: !lockstep.is_empty(),
                episode: self.episode,
            };
            // Only the clients alive before the tick goes out are waited for: one that comes up meanwhile may
            // have subscribed after the tick was sent, and answers from the next tick on.
            let clients: Vec<String> = lockstep
                .iter()
                .filter(|c| self.alive.is_alive(c))
                .cloned()
                .collect();
            let timeout = *lockstep_timeout;
            self.sim_clock.publish_stamped(&tick)?;
            self.wait_for_clients(&clients, timeout)?;
        }
        Ok(())
    }

    /// Blocks until every one of `clients` still alive has answered this tick, or `timeout` passes. Resets and
    /// judgements asked for meanwhile are served (a client may reset the scene between two ticks).
    fn wait_for_clients(&mut self, clients: &[String], timeout: Duration) -> Result<()> {
        let stamp = self.now();
        let deadline = Instant::now() + timeout;
        loop {
            let pending = clients
                .iter()
                .any(|c| self.alive.is_alive(c) && self.answered.get(c).is_none_or(|t| *t < stamp));
            if !pending {
                return Ok(());
            }
            if Instant::now() >= deadline {
                let late: Vec<&str> = clients
                    .iter()
                    .filter(|c| self.answered.get(*c).is_none_or(|t| *t < stamp))
                    .map(String::as_str)
                    .collect();
                let message = format!("went on without {late:?} after {timeout:?}");
                self.reject("lockstep_timeout", &message);
                return Ok(());
            }
            // Wake on the next command or answer.
            if let Some(r) = self.base_cmd.recv_timeout(Duration::from_micros(200)) {
                self.accept_base(r.msg);
            }
            if let Some(r) = self.arm_cmd.try_recv() {
                self.accept_arm(r.msg);
            }
            for r in self.acks.drain() {
                self.note_answer(&r.msg.node, r.msg.header.stamp);
            }
            self.serve_requests()?;
        }
    }

    /// Whether a hardware command was sent for the scene before the last reset.
    fn answers_old_scene(&self, stamp: Time) -> bool {
        self.reset_at.is_some_and(|r| stamp <= r)
    }

    fn take_commands(&mut self) {
        for r in self.base_cmd.drain() {
            self.accept_base(r.msg);
        }
        for r in self.arm_cmd.drain() {
            self.accept_arm(r.msg);
        }
    }

    fn note_answer(&mut self, source: &str, stamp: Time) {
        let entry = self.answered.entry(source.to_string()).or_insert(stamp);
        if stamp > *entry {
            *entry = stamp;
        }
    }

    fn accept_base(&mut self, cmd: BaseCommand) {
        self.note_answer(&cmd.source, cmd.header.stamp);
        if self.answers_old_scene(cmd.header.stamp) {
            return;
        }
        if cmd.mode != BaseCommand::MODE_VELOCITY {
            self.reject(
                "wrong_mode",
                "hw/base/cmd takes MODE_VELOCITY (a body twist) only",
            );
        } else if !cmd.target.iter().all(|v| v.is_finite()) {
            self.reject("non_finite", "hw/base/cmd with a NaN or infinite velocity");
        } else {
            self.base_held = Some(Held {
                command: cmd,
                at_s: self.elapsed_s,
            });
        }
    }

    fn accept_arm(&mut self, cmd: ArmCommand) {
        self.note_answer(&cmd.source, cmd.header.stamp);
        if self.answers_old_scene(cmd.header.stamp) {
            return;
        }
        if cmd.mode != ArmCommand::MODE_JOINTS {
            self.reject("wrong_mode", "hw/arm/cmd takes MODE_JOINTS only");
        } else if !(cmd.joints.iter().all(|v| v.is_finite()) && cmd.gripper.is_finite()) {
            self.reject("non_finite", "hw/arm/cmd with a NaN or infinite target");
        } else {
            // Consecutive targets over the time between the reports they answer.
            self.arm_target_velocity = match &self.arm_held {
                Some(previous) => stream_velocity(
                    &previous.command.joints,
                    &cmd.joints,
                    cmd.header
                        .stamp
                        .seconds_since(previous.command.header.stamp),
                    self.config.control_dt,
                ),
                None => [0.0; 7],
            };
            self.arm_held = Some(Held {
                command: cmd,
                at_s: self.elapsed_s,
            });
        }
    }

    /// Says why a command was refused on `<robot>/status/sim` (counted per reason).
    fn reject(&mut self, code: &str, message: &str) {
        let now = self.now();
        self.status.warn(now, code, message);
    }

    fn low_level_command(&self) -> LowLevelCommand {
        let mut command = LowLevelCommand::hold(self.world.robot());
        if let Some(held) = &self.base_held {
            if self.elapsed_s - held.at_s <= self.config.command_timeout.as_secs_f64() {
                command.base_velocity = held.command.target;
            }
        }
        if let Some(held) = &self.arm_held {
            command.joint_targets = held.command.joints;
            command.gripper = held.command.gripper;
            // Only a target that came in since the last tick is moving; one left standing is a target to stop at.
            if self.elapsed_s - held.at_s < 0.5 * self.config.control_dt {
                command.joint_velocities = self.arm_target_velocity;
            }
        }
        command
    }

    fn serve_requests(&mut self) -> Result<()> {
        while let Some(request) = self.reset.try_next() {
            let parsed = request
                .payload
                .clone()
                .and_then(|r| r.task.parse::<Task>().map(|task| (task, r.seed)));
            match parsed {
                Ok((task, seed)) => {
                    self.world = World::new(task, seed);
                    self.base_held = None;
                    self.arm_held = None;
                    self.tick = 0;
                    self.episode += 1;
                    self.reset_at = Some(self.now());
                    tracing::info!(%task, seed, "reset");
                    request.reply(&episode_reply(&self.world, self.now()))?;
                }
                Err(reason) => request.refuse(&reason)?,
            }
        }
        while let Some(request) = self.judge.try_next() {
            request.reply(&episode_reply(&self.world, self.now()))?;
        }
        Ok(())
    }

    fn publish_state(&mut self) -> Result<()> {
        let stamp = self.now();
        let r = *self.world.robot();
        let age = |at: Option<f64>| at.map(|t| self.elapsed_s - t).unwrap_or(f64::INFINITY);
        let base_age = age(self.base_held.as_ref().map(|h| h.at_s));
        let base = BaseState {
            header: Header::new(stamp, "odom"),
            pose: r.base_pose,
            velocity: r.base_velocity_in_odom(),
            target: r.base_pose,
            command_age_s: base_age.min(1e9),
            mode: if base_age <= self.config.command_timeout.as_secs_f64() {
                BaseState::MODE_VELOCITY
            } else {
                BaseState::MODE_IDLE
            },
        };
        self.base_state.publish_stamped(&base)?;
        let tool = crate::math::pose_to_urdf(&self.tool_in_arm_base());
        let arm_age = age(self.arm_held.as_ref().map(|h| h.at_s));
        let arm = ArmState {
            header: Header::new(stamp, "base_link"),
            position: r.joints,
            velocity: r.joint_velocities,
            tool_pose: PoseMsg::new(tool.position, tool.quaternion),
            gripper: r.gripper,
            command_age_s: arm_age.min(1e9),
            mode: if self.arm_held.is_some() {
                ArmState::MODE_TRACKING
            } else {
                ArmState::MODE_IDLE
            },
        };
        self.arm_state.publish_stamped(&arm)?;
        Ok(())
    }

    fn tool_in_arm_base(&self) -> crate::math::Pose {
        let frames = self.world.frames();
        frames.arm_base.inverse() * frames.tool
    }

    fn publish_images(&mut self) -> Result<()> {
        let (w, h) = self.config.image_size;
        let stamp = self.now();
        for (camera, publisher) in Camera::ALL.into_iter().zip(&self.images) {
            let image = self.world.render(camera, w, h);
            let frame = match camera {
                Camera::Base => urdf::links::BASE_CAMERA,
                Camera::Wrist => urdf::links::WRIST_CAMERA,
            };
            let msg = ImageMsg::rgb8(Header::new(stamp, frame), w, h, image.rgb);
            publisher.publish_stamped(&msg)?;
        }
        Ok(())
    }
}
