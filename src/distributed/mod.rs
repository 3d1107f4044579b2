//! `stack eval` over the real distributed stack: `sim serve` (the robot's hub, a Zenoh router, on simulated
//! time), `base run`, `arm run`, `executor run`, `policy serve` and `replay record` (the recorder) as separate
//! processes, all lock-stepped with the simulator (`bus::lockstep`), and this process as the operator.
//!
//! The operator is itself lock-stepped (node `eval`, stamping on simulated time): between two ticks it resets
//! the scene, announces the episode, judges it once per policy period and takes the digest of what crossed
//! the bus, so every episode starts and ends at the same simulated instant whatever the load; after the END
//! it waits for the recorder's report of the episode's `.rrd`. If the policy server dies mid-rollout, the daemons
//! stop the robot (their controller is gone), the episode is recorded as failed with the reason and whether
//! the robot held still, and the server is started again for the next episode.

use std::time::Duration;

use anyhow::{bail, Context, Result};
use bus::episode::EpisodeOperator;
use bus::liveliness::AliveWatch;
use bus::lockstep::{ticks_per_period, Lockstep, Newest};
use bus::msg::sensor_msgs::Image;
use bus::msg::tidybot_msgs::{ActionChunk, ArmState, BaseState, SimEpisode, SimTick, Status};
use bus::{Camera, Delivery, Node, Subscriber};
use executor::Counters;
use policy::checkpoint::Checkpoint;
use sim::digest::EpisodeDigest;

use crate::eval::rollouts::{Measured, Rollouts};
use crate::eval::{episode_path, EpisodeResult, EvalArgs};
use crate::rollout::POLICY_DT;

mod observe;
mod processes;

use crate::session::{Running, EVAL_NODE, START_LIMIT};
pub(crate) use observe::{
    executor_counters, lost_motion_node, motion_node_names, newest, recording_of, robot_holding,
    verdict, MotionNode,
};
pub(crate) use processes::{start, LOST_WATCH_S};

/// Longest wall-clock wait for the next tick before the simulator counts as gone (longer than the
/// simulator waits for a slow node, its `--lockstep-timeout-ms`).
const TICK_LIMIT: Duration = Duration::from_secs(60);

/// What the operator reads and writes on the bus.
struct Operator {
    lockstep: Lockstep,
    alive: AliveWatch,
    episodes: EpisodeOperator,
    images: Vec<Subscriber<Image>>,
    /// The recorder's report of each finished episode.
    recorded: Subscriber<Status>,
    base: Newest<BaseState>,
    arm: Newest<ArmState>,
    chunks: Subscriber<ActionChunk>,
    executor_status: Newest<Status>,
    /// The newest tick, not answered yet: the simulator waits while the operator works.
    held: SimTick,
    _alive: bus::liveliness::AliveToken,
}

/// Why an episode ended early.
enum Ending {
    Judged(SimEpisode),
    Lost { node: MotionNode, robot_held: bool },
}

impl Operator {
    fn open(node: Node, task: &str) -> Result<Self> {
        // Episode events on simulated time, so the recorder knows which frames an END closes.
        let clock = bus::sim_clock::SimClock::follow(&node)?;
        let node = node.with_clock(clock);
        let keys = node.keys().clone();
        let lockstep = Lockstep::new(&node)?;
        let images = Camera::ALL
            .into_iter()
            .map(|c| node.subscriber::<Image>(&keys.camera_image(c), Delivery::Fifo(64)))
            .collect::<Result<Vec<_>, _>>()?;
        let operator = Self {
            base: newest(&node, &keys.base_state())?,
            arm: newest(&node, &keys.arm_state())?,
            chunks: node.subscriber(&keys.policy_chunk(), Delivery::Fifo(64))?,
            executor_status: newest(&node, &keys.status(executor::node::NODE_NAME)?)?,
            recorded: node.subscriber(
                &keys.status(replay::recorder::NODE_NAME)?,
                Delivery::Fifo(64),
            )?,
            alive: node.watch_alive()?,
            images,
            lockstep,
            held: SimTick::default(),
            _alive: node.declare_alive()?,
            episodes: EpisodeOperator::new(node, task, 0)?,
        };
        Ok(operator)
    }

    /// Answers the held tick and holds the next one.
    fn advance(&mut self) -> Result<&SimTick> {
        self.lockstep.ack(&self.held)?;
        // In slices, so that a simulator that is gone is said at once rather than after the whole limit.
        let deadline = std::time::Instant::now() + TICK_LIMIT;
        loop {
            if let Some(tick) = self.lockstep.next_tick(Duration::from_millis(200)) {
                self.held = tick;
                return Ok(&self.held);
            }
            if !self.alive.is_alive("sim") {
                bail!("the simulator (the robot's router) is gone");
            }
            if std::time::Instant::now() > deadline {
                bail!("the simulator stopped ticking for {TICK_LIMIT:?}");
            }
        }
    }

    /// Keeps answering ticks until every node is alive (the robot idles meanwhile), then holds the next
    /// tick to work between.
    fn wait_for_nodes(&mut self, processes: &mut Running, limit: Duration) -> Result<()> {
        let deadline = std::time::Instant::now() + limit;
        // The tick held since the last episode ended (a no-op answer before the first one).
        self.lockstep.ack(&self.held)?;
        loop {
            processes.check()?;
            let missing = processes.missing(&self.alive);
            if missing.is_empty() {
                return self.hold_a_tick();
            }
            if std::time::Instant::now() > deadline {
                bail!("{missing:?} did not come up within {limit:?} (logs beside the recordings)");
            }
            // The simulator ticks only once it knows of us; before that, wait on liveliness alone.
            if self.alive.is_alive("sim") {
                match self.lockstep.next_tick(Duration::from_millis(50)) {
                    Some(tick) => {
                        self.held = tick;
                        self.lockstep.ack(&self.held)?;
                    }
                    None => continue,
                }
            } else {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }

    /// Holds a tick to work between (the first one after the nodes came up).
    fn hold_a_tick(&mut self) -> Result<()> {
        self.held = self
            .lockstep
            .next_tick(TICK_LIMIT)
            .context("the simulator does not tick")?;
        Ok(())
    }

    fn judge(&self) -> Result<SimEpisode> {
        self.episodes
            .judge(Duration::from_secs(10))
            .map_err(|e| anyhow::anyhow!("judging the episode: {e}"))?
            .context("the simulator does not judge episodes")
    }

    fn counters(&mut self) -> Counters {
        executor_counters(&mut self.executor_status)
    }

    fn robot_holding(&mut self) -> bool {
        robot_holding(&mut self.base, &mut self.arm)
    }
}

/// One episode as the operator follows it: what its result needs (the recorder writes the recording).
struct Rollout {
    digest: EpisodeDigest,
    chunks: usize,
    steps: usize,
}

impl Rollout {
    /// One policy period's frame: both images (stamped `t`) and the daemons' states into the digest, and the
    /// chunks that came since the last frame. Returns those chunks' inference latencies (s).
    fn frame(&mut self, op: &mut Operator, step: u64, t: bus::Time) -> Vec<f64> {
        let images: Vec<Option<Image>> = op
            .images
            .iter()
            .map(|s| {
                s.drain()
                    .into_iter()
                    .map(|r| r.msg)
                    .find(|i| i.header.stamp == t)
            })
            .collect();
        // The daemons publish this tick's states right after answering it.
        op.base.wait_for_stamp(t, Duration::from_secs(2));
        op.arm.wait_for_stamp(t, Duration::from_secs(2));
        let state = match (op.base.get().cloned(), op.arm.get().cloned()) {
            (Some(b), Some(a)) => bus::layout::observation_state(&b, &a),
            _ => [0.0; bus::layout::STATE_DIM],
        };
        let latencies: Vec<f64> = op
            .chunks
            .drain()
            .into_iter()
            .map(|c| c.msg.inference_latency_s)
            .collect();
        self.chunks += latencies.len();
        self.digest.add_values(&state);
        if let [Some(base), Some(wrist)] = &images[..] {
            for i in [base, wrist] {
                self.digest.add_image(&sim::render::Image {
                    width: i.width,
                    height: i.height,
                    rgb: i.data.clone(),
                });
            }
        }
        self.steps = step as usize;
        latencies
    }
}

/// A distributed evaluation session.
pub struct Session {
    processes: Running,
    operator: Operator,
    ticks_per_period: u64,
    /// Latency of every chunk seen (ms).
    latencies_ms: Vec<f64>,
}

impl Session {
    /// Starts every process and waits until all are up.
    pub fn start(args: &EvalArgs, ckpt: &Checkpoint) -> Result<Self> {
        let logs = args.out.join("logs");
        let (mut processes, session) = start(args, &ckpt.meta.config, &logs)?;
        let node = processes
            .join_when_up(EVAL_NODE, &session, START_LIMIT)
            .context("connecting to the simulator's router")?;
        let mut operator = Operator::open(node, &args.scenes.task.to_string())?;
        operator.wait_for_nodes(&mut processes, START_LIMIT)?;
        let ticks_per_period = ticks_per_period(POLICY_DT, operator.held.dt);
        tracing::info!("distributed stack up on {}", processes.hub());
        Ok(Self {
            processes,
            operator,
            ticks_per_period,
            latencies_ms: Vec::new(),
        })
    }

    fn counters(&mut self) -> Counters {
        self.operator.counters()
    }
}

impl Rollouts for Session {
    /// One rollout on scene `seed`, recorded to `out/episode_seed_<seed>.rrd`.
    fn episode(&mut self, args: &EvalArgs, seed: u64) -> Result<EpisodeResult> {
        let op = &mut self.operator;
        // Between two ticks: the scene, the handover, then time goes on.
        op.episodes
            .reset(seed, Duration::from_secs(10))
            .map_err(|e| anyhow::anyhow!("resetting the scene: {e}"))?;
        op.episodes
            .start("policy")
            .map_err(|e| anyhow::anyhow!("starting the episode: {e}"))?;
        for s in &op.images {
            s.drain();
        }
        op.chunks.drain();
        let start_s = op.held.header.stamp.as_secs_f64();
        // A rerun of the same scenes replaces their recordings (the recorder never overwrites one).
        let recording = episode_path(&args.out, seed);
        if recording.exists() {
            std::fs::remove_file(&recording)
                .with_context(|| format!("removing the old {}", recording.display()))?;
        }
        let mut rollout = Rollout {
            digest: EpisodeDigest::new(),
            chunks: 0,
            steps: 0,
        };
        let ending = loop {
            let tick = op.advance()?.clone();
            if tick.tick % self.ticks_per_period != 0 {
                continue;
            }
            let step = tick.tick / self.ticks_per_period;
            let latencies = rollout.frame(op, step, tick.header.stamp);
            self.latencies_ms.extend(latencies.iter().map(|s| s * 1e3));
            // As on the wall clock (`realtime`): only the motion processes may be lost mid-episode.
            self.processes.check_all_but(&motion_node_names())?;
            if let Some(node) = lost_motion_node(&op.alive) {
                // Watch the robot stop, answering ticks meanwhile.
                let watch_ticks = (LOST_WATCH_S / tick.dt).round() as u64;
                for _ in 0..watch_ticks {
                    op.advance()?;
                }
                self.processes.check_all_but(&motion_node_names())?;
                break Ending::Lost {
                    node,
                    robot_held: op.robot_holding(),
                };
            }
            // As on the wall clock: a simulator that died since the check above is named, not its silence.
            let judged = self
                .processes
                .unless_one_exited(&motion_node_names(), op.judge())?;
            if judged.success || judged.timed_out {
                break Ending::Judged(judged);
            }
        };
        // `judged` carries the judge's counts, also when the policy was lost (the simulator still answers).
        let (success, elapsed_s, lost, robot_held, judged) = match ending {
            Ending::Judged(j) => (j.success, j.elapsed_s, None, None, Some(j)),
            Ending::Lost { node, robot_held } => {
                let elapsed = op.held.header.stamp.as_secs_f64() - start_s;
                (
                    false,
                    elapsed,
                    Some(node),
                    Some(robot_held),
                    op.judge().ok(),
                )
            }
        };
        let failure = lost.map(MotionNode::failure);
        let (grasps, max_cube_lift_m) = judged.map_or((0, 0.0), |j| (j.grasps, j.max_cube_lift_m));
        let verdict = verdict(failure.as_deref(), success);
        op.episodes
            .end(success, &verdict)
            .map_err(|e| anyhow::anyhow!("ending the episode: {e}"))?;
        let recording = recording_of(&op.recorded, op.episodes.control().index())?;
        if let Some(node) = lost {
            self.processes.restart(node.name)?;
            self.operator
                .wait_for_nodes(&mut self.processes, START_LIMIT)?;
        }
        Ok(EpisodeResult {
            seed,
            success,
            steps: rollout.steps,
            elapsed_s,
            chunks: rollout.chunks,
            grasps,
            max_cube_lift_m,
            digest: rollout.digest.hex(),
            recording,
            failure,
            robot_held,
        })
    }

    fn finish(&mut self) -> Measured {
        Measured {
            // The executor's counters run over the whole session.
            counters: self.counters(),
            latencies_ms: std::mem::take(&mut self.latencies_ms),
            wall_clock: None,
        }
    }
}
