//! `policy serve`: the policy as a bus node. Both cameras and the base/arm state come in; every new camera
//! frame is encoded once (the robot-side cache of `inference::Policy`); a chunk is sampled when the robot
//! needs one (the first frame, then every n_action_steps frames) and published on `<robot>/policy/chunk`
//! with the stamp of the newest observation used. `<robot>/policy/info` answers what is being served.
//! Inputs that are missing, stale or malformed are reported on `<robot>/status/policy`, never used.
//!
//! On the wall clock (`run`) it follows the episode events: a START (or HANDOVER) naming `policy` starts a
//! fresh observation history from the first frame after it and sends that frame's chunk at once; while
//! anyone else is in charge it sends nothing. Chunks are asked for early by the measured latency
//! (`lead::ChunkLead`), so the next arrives before the executed rows of the current one run out.
//!
//! Lock-stepped with the simulator (`run_lockstep`), it answers every tick of `<robot>/sim/clock`: on a tick
//! with camera frames it waits for the daemons' states of that tick, infers if a chunk is due, and answers
//! after publishing, so simulated time waits for the network. A new scene (the tick's episode counter)
//! starts a fresh observation history.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result};
use bus::lockstep::{Lockstep, Newest};
use bus::msg::sensor_msgs::{encodings, Image};
use bus::msg::tidybot_msgs::{ActionChunk, ArmState, BaseState, EpisodeEvent, Status};
use bus::time::Time;
use bus::{Camera, Delivery, Node, Publisher, Qos, Subscriber};
use candle_core::{DType, Device};

use crate::checkpoint::Checkpoint;
use crate::lead::ChunkLead;
use crate::planner::ChunkPlanner;
use crate::sampler::{flag_value, InitialNoise, SamplerKind};

mod pairing;
mod replies;
use pairing::{FramePairing, Pairing};

/// How far ahead of this machine's clock a camera frame may be stamped (s).
pub use bus::time::MAX_AHEAD_S;

/// Name of the server's node (`<robot>/alive/policy`, `<robot>/status/policy`).
pub const NODE_NAME: &str = "policy";

#[derive(Debug, Clone)]
pub struct ServeOptions {
    pub sampler: SamplerKind,
    pub initial: InitialNoise,
    pub seed: u64,
    /// Policy period (s), written into every chunk.
    pub dt: f64,
    /// Largest gap between a frame's camera stamps and the states it is paired with, and the longest wait
    /// for a late camera's image.
    pub max_skew_s: f64,
    /// Largest gap between the images of one frame (independent cameras never share a stamp).
    pub max_camera_skew_s: f64,
    /// Answer the simulator's ticks (`run_lockstep`) rather than polling on the wall clock.
    pub lockstep: bool,
    /// Frames between chunks (the execution horizon); None: the checkpoint's deployment horizon, else its
    /// `n_action_steps`.
    pub n_action_steps: Option<usize>,
    /// Rows of the running chunk a prefix-conditioned network is given at most; None: the checkpoint's
    /// `prefix_rows`, 0: none.
    pub prefix_rows: Option<usize>,
    /// Extra time every chunk takes before it is published (a deliberately slowed server, for tests of the
    /// executor's latency handling); zero in use.
    pub inject_delay: Duration,
}

impl Default for ServeOptions {
    fn default() -> Self {
        Self {
            sampler: SamplerKind::Cp1,
            initial: InitialNoise::Unit,
            seed: 0,
            dt: bus::layout::POLICY_DT,
            max_skew_s: 0.1,
            max_camera_skew_s: 0.5 * bus::layout::POLICY_DT,
            lockstep: false,
            n_action_steps: None,
            prefix_rows: None,
            inject_delay: Duration::ZERO,
        }
    }
}

/// What a frame is made of, or why it could not be made.
enum Frame {
    Ready {
        stamp: Time,
        /// When the frame was found complete (node clock).
        complete_at: Time,
        images: Vec<Vec<u8>>,
        state: Vec<f64>,
    },
    Waiting,
    Refused(&'static str, String),
}

pub struct PolicyServer {
    planner: ChunkPlanner,
    options: ServeOptions,
    n_action_steps: usize,
    /// The weights' precision, as asked for.
    dtype: DType,
    cameras: Vec<Camera>,
    images: Vec<Newest<Image>>,
    base: Newest<BaseState>,
    arm: Newest<ArmState>,
    chunks: Publisher<ActionChunk>,
    status: Publisher<Status>,
    info: bus::service::Service<Status, Status>,
    lockstep: Option<Lockstep>,
    _alive: bus::liveliness::AliveToken,
    /// Which camera images make the next frame.
    pairing: FramePairing,
    chunks_published: u64,
    /// Stamp of the frame the last chunk came from (wall clock: when the next is due).
    last_chunk_stamp: Option<Time>,
    lead: ChunkLead,
    events: Subscriber<EpisodeEvent>,
    /// Wall clock: frames stamped before this are not of the episode the policy is in charge of; None
    /// while somebody else is in charge. Open until the first episode event (a server used on its own).
    episode_start: Option<Time>,
    node: Node,
}

impl PolicyServer {
    pub fn new(
        node: Node,
        ckpt: &Checkpoint,
        options: ServeOptions,
        dtype: DType,
        device: &Device,
    ) -> Result<Self> {
        let mut config = ckpt.meta.config.clone();
        config.deploy(options.n_action_steps)?;
        let cameras = config
            .observation
            .cameras
            .iter()
            .map(|c| match c.as_str() {
                "base" => Ok(Camera::Base),
                "wrist" => Ok(Camera::Wrist),
                other => anyhow::bail!("camera `{other}` is not on the bus (base, wrist)"),
            })
            .collect::<Result<Vec<_>>>()?;
        let keys = node.keys().clone();
        let images = cameras
            .iter()
            .map(|&c| {
                node.subscriber::<Image>(&keys.camera_image(c), Delivery::Latest(1))
                    .map(Newest::new)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut planner = ChunkPlanner::new(
            ckpt,
            options.sampler,
            options.initial,
            options.seed,
            dtype,
            device,
        )?;
        if let Some(rows) = options.prefix_rows {
            planner.limit_prefix(rows);
        }
        Ok(Self {
            planner,
            n_action_steps: config.n_action_steps,
            dtype,
            cameras,
            images,
            base: Newest::new(node.subscriber(&keys.base_state(), Delivery::Latest(1))?),
            arm: Newest::new(node.subscriber(&keys.arm_state(), Delivery::Latest(1))?),
            chunks: node.publisher(&keys.policy_chunk(), Qos::COMMAND)?,
            status: node.publisher(&keys.status(NODE_NAME)?, Qos::STREAM)?,
            info: node.service(&keys.policy_info())?,
            // Subscribed to the ticks before going alive: the simulator waits for us from then on.
            lockstep: options.lockstep.then(|| Lockstep::new(&node)).transpose()?,
            _alive: node.declare_alive()?,
            pairing: FramePairing::new(options.dt, options.max_camera_skew_s, options.max_skew_s),
            chunks_published: 0,
            last_chunk_stamp: None,
            lead: ChunkLead::default(),
            events: node.subscriber(&keys.episode_event(), Delivery::Fifo(64))?,
            episode_start: Some(Time::ZERO),
            options,
            node,
        })
    }

    /// What it serves and how, in one line: the model, then every sampling option as its flag spells it
    /// (the launcher's tests read it back from the log, so no option is lost on the way).
    pub fn describe(&self) -> String {
        let prefix = match self.planner.prefix_rows() {
            0 => String::new(),
            n => format!(", up to {n} given rows"),
        };
        format!(
            "serving {}: sampler {}, initial {}, dtype {}, {} rows per chunk{prefix}",
            self.planner.model_id(),
            flag_value(self.options.sampler),
            flag_value(self.options.initial),
            self.dtype_name(),
            self.n_action_steps
        )
    }

    /// The weights' precision as `--dtype` spells it.
    fn dtype_name(&self) -> String {
        crate::device::dtype_name(self.dtype)
    }

    pub fn model_id(&self) -> &str {
        self.planner.model_id()
    }

    pub fn chunks_published(&self) -> u64 {
        self.chunks_published
    }

    pub fn frames_encoded(&self) -> u64 {
        self.planner.frames_encoded()
    }

    /// The newest complete frame: images of every camera within `max_camera_skew_s` of each other, stamped
    /// with the newest (`pairing`), with base and arm states no further than `max_skew_s` from it.
    fn frame(&mut self) -> Frame {
        let latest: Vec<Option<Image>> = self.images.iter_mut().map(|s| s.get().cloned()).collect();
        let Some(images) = latest.into_iter().collect::<Option<Vec<Image>>>() else {
            return Frame::Waiting;
        };
        let stamps: Vec<Time> = images.iter().map(|i| i.header.stamp).collect();
        let (Some(&newest), Some(&oldest)) = (stamps.iter().max(), stamps.iter().min()) else {
            return Frame::Waiting;
        };
        let now = self.node.clock().now();
        // An image stamped ahead of this clock (a wrong clock, a forged frame) would hold back every real
        // frame after it as older: refused before it can be paired, and the real ones go on.
        let ahead = newest.seconds_since(now);
        if ahead > MAX_AHEAD_S {
            return Frame::Refused(
                "future_stamp",
                format!("camera frame stamped {ahead:.3} s ahead of this clock"),
            );
        }
        // Every image of the frame must be of the episode the policy is in charge of.
        if self.episode_start.is_none_or(|start| oldest <= start) {
            return Frame::Waiting;
        }
        let stamp = match self.pairing.pair(&stamps, now) {
            Pairing::Frame(stamp) => stamp,
            Pairing::Waiting => return Frame::Waiting,
            Pairing::Skewed { spread_s } => {
                let at: Vec<String> = self
                    .cameras
                    .iter()
                    .zip(&stamps)
                    .map(|(cam, t)| format!("{cam} at {t:?}"))
                    .collect();
                return Frame::Refused(
                    "camera_skew",
                    format!(
                        "camera images {spread_s:.3} s apart (more than {:.3} s): {}",
                        self.options.max_camera_skew_s,
                        at.join(", ")
                    ),
                );
            }
        };
        let n = self.planner.image_size();
        for (cam, img) in self.cameras.iter().zip(&images) {
            if img.encoding != encodings::RGB8
                || img.width as usize != n
                || img.height as usize != n
                || img.data.len() != n * n * 3
            {
                return Frame::Refused(
                    "bad_image",
                    format!(
                        "{cam} camera: {}x{} {} with {} bytes, expected {n}x{n} rgb8",
                        img.width,
                        img.height,
                        img.encoding,
                        img.data.len()
                    ),
                );
            }
        }
        let (Some(base), Some(arm)) = (self.base.get().cloned(), self.arm.get().cloned()) else {
            return Frame::Refused("missing_state", "no base or arm state yet".into());
        };
        for (what, t) in [("base", base.header.stamp), ("arm", arm.header.stamp)] {
            let skew = t.seconds_since(stamp).abs();
            if skew > self.options.max_skew_s {
                return Frame::Refused(
                    "stale_state",
                    format!("{what} state {skew:.3} s from the cameras"),
                );
            }
        }
        let state = bus::layout::observation_state(&base, &arm).to_vec();
        Frame::Ready {
            stamp,
            complete_at: self.node.clock().now(),
            images: images.into_iter().map(|i| i.data).collect(),
            state,
        }
    }

    /// Takes in a new frame if one is complete and publishes a chunk when one is due; true when it published.
    pub fn poll(&mut self) -> Result<bool> {
        self.answer_info();
        let (stamp, complete_at, images, state) = match self.frame() {
            Frame::Waiting => return Ok(false),
            Frame::Refused(code, message) => {
                self.report(Status::WARN, code, &message);
                return Ok(false);
            }
            Frame::Ready {
                stamp,
                complete_at,
                images,
                state,
            } => (stamp, complete_at, images, state),
        };
        let stamp_s = stamp.as_nanos() as f64 * 1e-9;
        if let Err(e) = self
            .planner
            .push(stamp_s, images.iter().map(Vec::as_slice), &state)
        {
            self.report(Status::WARN, "bad_state", &e.to_string());
            return Ok(false);
        }
        if !self.next_chunk_due(stamp) {
            return Ok(false);
        }
        // On the wall clock the robot plays the running chunk's rows for as long as this one takes.
        let played_meanwhile = if self.options.lockstep {
            0
        } else {
            self.lead.periods(self.options.dt)
        };
        let mut message = self
            .planner
            .plan(self.options.dt, played_meanwhile, self.options.inject_delay)?
            .message;
        // The frame's stamp exactly as received, not as rounded through seconds.
        message.header.stamp = stamp;
        self.chunks.publish_stamped(&message)?;
        self.chunks_published += 1;
        self.last_chunk_stamp = Some(stamp);
        if !self.options.lockstep {
            let clock = self.node.clock();
            self.lead.note(
                complete_at.seconds_since(stamp),
                clock.now().seconds_since(complete_at),
            );
        }
        Ok(true)
    }

    /// Whether the frame stamped `stamp` is the one the next chunk comes from. Lock-stepped: every
    /// n_action_steps frames (simulated time waits for inference). On the wall clock: the frame `lead`
    /// periods before the last chunk's executed rows run out, counted on the stamps (a frame the server
    /// missed while it was busy does not shift the schedule).
    fn next_chunk_due(&self, stamp: Time) -> bool {
        if self.options.lockstep {
            return self.planner.due_every(self.n_action_steps);
        }
        let Some(last) = self.last_chunk_stamp else {
            return true;
        };
        let dt = self.options.dt;
        let periods = self.lead.periods_between_chunks(self.n_action_steps, dt);
        stamp.seconds_since(last) >= (periods as f64 - 0.5) * dt
    }

    /// Wall clock: takes in the episode events (see the module docs).
    fn follow_episodes(&mut self) {
        for event in self.events.drain() {
            let e = &event.msg;
            let Some(in_charge) = bus::episode::puts_in_charge(e, NODE_NAME) else {
                continue;
            };
            if in_charge {
                self.new_episode(e.episode_index);
            }
            self.episode_start = in_charge.then_some(e.header.stamp);
        }
    }

    /// A new scene: no frames, a chunk on the first frame, sampling noise from the episode's own seed.
    pub fn new_episode(&mut self, episode: u32) {
        self.last_chunk_stamp = None;
        self.planner.reset(
            self.options
                .seed
                .wrapping_add(u64::from(episode).wrapping_mul(0x9E37_79B9_7F4A_7C15)),
        );
    }

    /// Whether every camera's newest frame is stamped `t`.
    fn frames_at(&mut self, t: Time) -> bool {
        self.images
            .iter_mut()
            .all(|s| s.get().is_some_and(|i| i.header.stamp == t))
    }

    /// Answers the simulator's ticks until `stop` (see the module docs).
    pub fn run_lockstep(&mut self, stop: &AtomicBool) -> Result<()> {
        const STATE_WAIT: Duration = Duration::from_secs(2);
        let mut lockstep = self
            .lockstep
            .take()
            .context("the server was not configured for lockstep")?;
        while !stop.load(Ordering::Relaxed) {
            self.answer_info();
            let Some((tick, new_episode)) =
                lockstep.next_tick_in_episode(Duration::from_millis(50))
            else {
                continue;
            };
            if new_episode {
                self.new_episode(tick.episode);
            }
            let t = tick.header.stamp;
            if self.frames_at(t) {
                // The daemons publish their state of this tick right after answering it; a dead daemon is
                // reported by poll() as a stale state.
                let waited = self.base.wait_for_stamp(t, STATE_WAIT)
                    && self.arm.wait_for_stamp(t, STATE_WAIT);
                if !waited {
                    tracing::warn!("no base/arm state for the frame at {t:?}");
                }
                self.poll()?;
            }
            lockstep.ack(&tick)?;
        }
        Ok(())
    }

    /// Polls until `stop`.
    pub fn run(&mut self, stop: &AtomicBool) -> Result<()> {
        while !stop.load(Ordering::Relaxed) {
            self.follow_episodes();
            if !self.poll()? {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        Ok(())
    }
}

/// Opens the checkpoint and serves it until killed.
pub fn serve(
    node: Node,
    ckpt_dir: &std::path::Path,
    options: ServeOptions,
    dtype: DType,
    device: &Device,
) -> Result<()> {
    let lockstep = options.lockstep;
    let ckpt = Checkpoint::load(ckpt_dir, device)
        .with_context(|| format!("loading {}", ckpt_dir.display()))?;
    let mut server = PolicyServer::new(node, &ckpt, options, dtype, device)?;
    // On stderr whatever the log filter: the first thing a user (or a launcher's log) should see.
    eprintln!("{}", server.describe());
    let stop = AtomicBool::new(false);
    if lockstep {
        server.run_lockstep(&stop)
    } else {
        server.run(&stop)
    }
}
