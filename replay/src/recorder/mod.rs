//! The recorder node (`replay record`): everything that crosses the bus during an episode, written per
//! episode as one rerun `.rrd` and, for a successful demonstration, as one episode of a LeRobot v3 dataset.
//!
//! An episode runs from its START event to its END (`<robot>/episode/event`). A frame is a pair of camera
//! images with the same stamp; its state is the daemons' newest state at or before that stamp, and its
//! action the command the controller sent in answer to it: the first base/arm command stamped after the
//! frame (the policy's executor plays one tick later, a teleoperator's next message), read when the next
//! frame arrives. An END is complete once everything stamped up to it has arrived: lock-stepped, at the first
//! tick at or after the END's stamp (ticks travel last, `bus::lockstep`); on the wall clock after a short
//! grace. A finished episode is announced on `<robot>/status/recorder` with the recording's path.
//!
//! Demonstrations are episodes no policy was in charge of; only successful ones go into the dataset, whole
//! or not at all (`DatasetWriter::append`). A stop (SIGINT/SIGTERM) finishes the recording of the episode
//! in progress, marked interrupted, and keeps it out of the dataset.

mod finish;
mod memory;
mod pairing;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use bus::layout::observation_state;
use bus::lockstep::Lockstep;
use bus::msg::diagnostic_msgs::KeyValue;
use bus::msg::sensor_msgs::Image;
use bus::msg::tidybot_msgs::{
    ActionChunk, ArmCommand, ArmState, BaseCommand, BaseState, EpisodeEvent, Status,
};
use bus::time::Time;
use bus::{Camera, Delivery, Node, Publisher, Qos, Subscriber};

use crate::rrd::robot::RobotConfiguration;
use crate::rrd::EpisodeRecorder;
use dataset::{DatasetWriter, Episode, Frame, RgbImage};
use pairing::{answering_action, rgb_of, History};

/// The recorder's node name (`<robot>/status/recorder`, `<robot>/alive/recorder`).
pub const NODE_NAME: &str = "recorder";
/// Dataset frame rate: the policy's period.
pub const FPS: f64 = 10.0;
/// On the wall clock, how long after an END the last frames may still be in flight.
const END_GRACE: Duration = Duration::from_millis(300);
/// How long a lock-stepped END waits for the daemons' state of the last frame (published after their
/// answer to its tick).
const LAST_STATE_WAIT: Duration = Duration::from_secs(2);
/// Frames kept while no episode runs, or waiting for their second image.
const MAX_UNPAIRED: usize = 32;

#[derive(Debug, Clone)]
pub struct RecorderConfig {
    /// Where every episode's `.rrd` goes (`episode_seed_<seed>.rrd`).
    pub rrd_dir: PathBuf,
    /// The dataset successful demonstrations are appended to (their `.rrd` then goes to `DATASET/rrd/`).
    pub dataset: Option<PathBuf>,
    /// Follow the simulator's ticks (`bus::lockstep`).
    pub lockstep: bool,
    /// The episodes are the simulator's: draw the scene each START's task and seed name into its `.rrd`.
    pub sim_scene: bool,
}

/// One episode being recorded.
struct Take {
    start: EpisodeEvent,
    /// Whether a policy was in charge at any point (then it is no demonstration).
    policy_in_charge: bool,
    recorder: EpisodeRecorder,
    /// The dataset's frames (demonstrations only).
    frames: Vec<Frame>,
    /// The newest frame, waiting for the command that answers it.
    pending: Option<(Time, [RgbImage; 2])>,
    step: i64,
    /// Robot time of the last frame written (s since the START).
    last_frame_s: f64,
    /// The END, and when it arrived.
    ending: Option<(EpisodeEvent, Instant)>,
}

impl Take {
    fn robot_time_s(&self, t: Time) -> f64 {
        (t.as_nanos() - self.start.header.stamp.as_nanos()) as f64 * 1e-9
    }
}

/// What happened to a finished episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    pub episode_index: u32,
    pub seed: u64,
    pub rrd: PathBuf,
    /// Its index in the dataset, for a kept demonstration.
    pub dataset_episode: Option<usize>,
    pub frames: usize,
    pub verdict: String,
}

/// What a recorder did over its run: counts and the last episode (a run of hours keeps no list of them).
#[derive(Debug, Default, Clone, PartialEq)]
pub struct RunSummary {
    pub episodes: u64,
    /// Episodes kept in the dataset as demonstrations.
    pub demonstrations: u64,
    pub last: Option<Recorded>,
}

impl RunSummary {
    fn add(&mut self, recorded: Recorded) {
        self.episodes += 1;
        self.demonstrations += u64::from(recorded.dataset_episode.is_some());
        self.last = Some(recorded);
    }
}

pub struct Recorder {
    config: RecorderConfig,
    events: Subscriber<EpisodeEvent>,
    cameras: [Subscriber<Image>; 2],
    /// Images waiting for the other camera's image of the same stamp.
    unpaired: BTreeMap<Time, [Option<RgbImage>; 2]>,
    base: History<BaseState>,
    arm: History<ArmState>,
    base_cmd: History<BaseCommand>,
    arm_cmd: History<ArmCommand>,
    chunks: Subscriber<ActionChunk>,
    status: Publisher<Status>,
    lockstep: Option<Lockstep>,
    newest_tick: Option<Time>,
    dataset: Option<DatasetWriter>,
    take: Option<Take>,
    /// Frames left out: an unreadable image, or no robot state yet.
    pub frames_dropped: u64,
    /// Keeps the session (and so the subscriptions) open.
    _node: Node,
    _alive: bus::liveliness::AliveToken,
}

impl Recorder {
    pub fn new(node: Node, config: RecorderConfig) -> Result<Self> {
        let keys = node.keys().clone();
        let camera =
            |c: Camera| node.subscriber::<Image>(&keys.camera_image(c), Delivery::Fifo(256));
        Ok(Self {
            events: node.subscriber(&keys.episode_event(), Delivery::Fifo(256))?,
            cameras: [camera(Camera::Base)?, camera(Camera::Wrist)?],
            unpaired: BTreeMap::new(),
            base: History::new(&node, &keys.base_state())?,
            arm: History::new(&node, &keys.arm_state())?,
            base_cmd: History::new(&node, &keys.base_cmd_any())?,
            arm_cmd: History::new(&node, &keys.arm_cmd_any())?,
            chunks: node.subscriber(&keys.policy_chunk(), Delivery::Fifo(256))?,
            status: node.publisher(&keys.status(NODE_NAME)?, Qos::COMMAND)?,
            lockstep: if config.lockstep {
                Some(Lockstep::new(&node)?)
            } else {
                None
            },
            newest_tick: None,
            dataset: None,
            take: None,
            frames_dropped: 0,
            _alive: node.declare_alive()?,
            _node: node,
            config,
        })
    }

    /// Records until `stop`; the episode in progress then is finished as interrupted.
    pub fn run(&mut self, stop: &AtomicBool) -> Result<RunSummary> {
        let mut summary = RunSummary::default();
        while !stop.load(Ordering::Relaxed) {
            let tick = match &self.lockstep {
                Some(lockstep) => lockstep.next_tick(Duration::from_millis(20)),
                None => {
                    std::thread::sleep(Duration::from_millis(10));
                    None
                }
            };
            if let Some(tick) = &tick {
                self.newest_tick = Some(tick.header.stamp);
            }
            for recorded in self.poll()? {
                summary.add(recorded);
            }
            if let (Some(lockstep), Some(tick)) = (&self.lockstep, &tick) {
                lockstep.ack(tick)?;
            }
        }
        if let Some(take) = self.take.take() {
            summary.add(self.finish(take, false, "interrupted: the recorder was stopped")?);
        }
        Ok(summary)
    }

    /// Takes in what arrived; returns the episodes finished meanwhile.
    pub fn poll(&mut self) -> Result<Vec<Recorded>> {
        let mut recorded = Vec::new();
        self.base_cmd.take_in();
        self.arm_cmd.take_in();
        self.base.take_in();
        self.arm.take_in();
        for event in self.events.drain() {
            recorded.extend(self.on_event(event.msg)?);
        }
        self.take_in_chunks()?;
        self.take_in_images()?;
        if let Some(done) = self.end_if_complete()? {
            recorded.push(done);
        }
        Ok(recorded)
    }

    fn on_event(&mut self, event: EpisodeEvent) -> Result<Option<Recorded>> {
        match event.kind {
            EpisodeEvent::START => {
                // The last episode, if still open: ended within its grace (it keeps its verdict), or never
                // ended (cut short).
                let cut = match self.take.take() {
                    Some(old) => Some(self.finish_ended(old)?),
                    None => None,
                };
                // An episode the recorder cannot open a recording for is reported and not recorded; the
                // recorder itself goes on (an event from the network must not stop it).
                if let Err(e) = self.begin(event) {
                    tracing::warn!("episode not recorded: {e:#}");
                }
                Ok(cut)
            }
            EpisodeEvent::HANDOVER => {
                if let Some(take) = &mut self.take {
                    take.policy_in_charge |= event.controller == "policy";
                    let at = take.robot_time_s(event.header.stamp);
                    let text = format!("handed over to {}", event.controller);
                    take.recorder.event(take.step, at, &text)?;
                }
                Ok(None)
            }
            EpisodeEvent::END => {
                if let Some(take) = &mut self.take {
                    take.ending = Some((event, Instant::now()));
                }
                Ok(None)
            }
            EpisodeEvent::RESET => match self.take.take() {
                Some(take) if take.ending.is_none() => Ok(Some(self.finish(
                    take,
                    false,
                    "abandoned: reset before it ended",
                )?)),
                other => {
                    self.take = other;
                    Ok(None)
                }
            },
            other => {
                tracing::warn!("episode event of unknown kind {other} ignored");
                Ok(None)
            }
        }
    }

    fn begin(&mut self, start: EpisodeEvent) -> Result<()> {
        let id = format!("{}-{}-seed-{}", start.controller, start.task, start.seed);
        let mut recorder = EpisodeRecorder::create(&self.config.rrd_dir, &id)?;
        recorder.event(
            0,
            0.0,
            &format!(
                "start {} seed {} with {} in charge",
                start.task, start.seed, start.controller
            ),
        )?;
        if self.config.sim_scene {
            match start.task.parse::<sim::Task>() {
                Ok(task) => recorder.scene(&sim::SceneSpec::generate(task, start.seed))?,
                Err(e) => tracing::warn!("no scene drawn for episode `{id}`: {e}"),
            }
        }
        // Frames up to the START belong to the last episode (a lock-stepped START is stamped with the
        // last tick of the one before).
        let from = start.header.stamp;
        self.unpaired.retain(|t, _| *t > from);
        self.take = Some(Take {
            policy_in_charge: start.controller == "policy",
            start,
            recorder,
            frames: Vec::new(),
            pending: None,
            step: 0,
            last_frame_s: 0.0,
            ending: None,
        });
        Ok(())
    }

    fn take_in_chunks(&mut self) -> Result<()> {
        for r in self.chunks.drain() {
            let Some(take) = &mut self.take else { continue };
            let c = r.msg;
            let width = c.action_dim.max(1) as usize;
            let rows: Vec<Vec<f32>> = c.actions.chunks(width).map(|r| r.to_vec()).collect();
            let at = take.robot_time_s(c.header.stamp);
            take.recorder
                .chunk(take.step, at, &rows, c.inference_latency_s)?;
        }
        Ok(())
    }

    fn take_in_images(&mut self) -> Result<()> {
        for (k, camera) in self.cameras.iter().enumerate() {
            for r in camera.drain() {
                match rgb_of(&r.msg) {
                    Ok(image) => {
                        self.unpaired.entry(r.msg.header.stamp).or_default()[k] = Some(image)
                    }
                    Err(why) => {
                        tracing::warn!("frame at {:?} left out: {why}", r.msg.header.stamp);
                        self.frames_dropped += 1;
                    }
                }
            }
        }
        // Bounded, should a camera fall silent.
        while self.unpaired.len() > MAX_UNPAIRED {
            self.unpaired.pop_first();
        }
        if self.take.is_none() {
            // A START may still be on its way (events and images travel at different priorities): the
            // newest frames wait for it, and `begin` keeps those of its episode.
            return Ok(());
        }
        let complete: Vec<Time> = self
            .unpaired
            .iter()
            .filter(|(_, pair)| pair.iter().all(Option::is_some))
            .map(|(t, _)| *t)
            .collect();
        for t in complete {
            let [Some(base), Some(wrist)] = self.unpaired.remove(&t).expect("listed above") else {
                unreachable!("only complete pairs are listed");
            };
            // A pair older than a complete one will not be completed any more.
            self.unpaired.retain(|u, _| *u > t);
            self.on_frame(t, [base, wrist])?;
        }
        Ok(())
    }

    fn on_frame(&mut self, t: Time, images: [RgbImage; 2]) -> Result<()> {
        let Some(mut take) = self.take.take() else {
            return Ok(());
        };
        let mut written = Ok(());
        if t > take.start.header.stamp && take.ending.is_none() {
            if let Some((t_prev, prev)) = take.pending.replace((t, images)) {
                written = self.write_frame(&mut take, t_prev, prev);
            }
        }
        self.take = Some(take);
        written
    }

    /// Writes the frame stamped `t` with the state and the answering command known now.
    fn write_frame(&mut self, take: &mut Take, t: Time, images: [RgbImage; 2]) -> Result<()> {
        let (Some(base), Some(arm)) = (self.base.at_or_before(t), self.arm.at_or_before(t)) else {
            tracing::warn!("frame at {t:?} left out: no robot state yet");
            self.frames_dropped += 1;
            return Ok(());
        };
        let state = observation_state(base, arm);
        let action = answering_action(
            &state,
            self.base_cmd.answer_to(t),
            self.arm_cmd.answer_to(t),
        );
        let state32 = state.map(|v| v as f32);
        let at = take.robot_time_s(t);
        take.last_frame_s = at;
        take.recorder
            .step(take.step, at, [&images[0], &images[1]], &state32, &action)?;
        take.recorder
            .robot(take.step, at, &RobotConfiguration::from_states(base, arm))?;
        take.step += 1;
        if self.config.dataset.is_some() && !take.policy_in_charge {
            take.frames.push(Frame {
                state: state32.to_vec(),
                action: action.to_vec(),
                images,
            });
        }
        Ok(())
    }
}

pub use finish::rrd_path;
