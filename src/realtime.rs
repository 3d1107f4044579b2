//! `stack eval --clock real`: the distributed stack on the wall clock, as a robot would run it. The
//! simulator ticks in real time at its control rate, nothing waits for anyone, inference takes the time it
//! takes; this process is the operator: it resets each scene, hands control to the policy with a START,
//! judges once per policy period (0.1 s of wall time) and ends the episode on success or time-out.
//!
//! Beside success it measures what the lock-stepped tables cannot show: each chunk's observation-to-action
//! latency and each row's lateness (the executor's own figures, from its status), stale rows, reserve ticks
//! and underruns, and the control-period jitter of the simulator and both daemons (how far the intervals
//! between their state reports, as they arrive here, stray from the 10 ms control period).

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use bus::episode::EpisodeOperator;
use bus::liveliness::AliveWatch;
use bus::lockstep::Newest;
use bus::msg::tidybot_msgs::{ActionChunk, ArmState, BaseState, SimEpisode, Status};
use bus::percentiles::Percentiles;
use bus::{Delivery, Node, Subscriber};
use executor::Counters;
use policy::checkpoint::Checkpoint;
use sim::digest::EpisodeDigest;

use crate::distributed::{
    executor_counters, lost_motion_node, motion_node_names, newest, recording_of, robot_holding,
    verdict, LOST_WATCH_S,
};
use crate::eval::rollouts::{Measured, Rollouts};
use crate::eval::{episode_path, EpisodeResult, EvalArgs, WallClockTiming};
use crate::rollout::POLICY_DT;
use crate::session::{Running, EVAL_NODE, START_LIMIT};

/// The simulator's and the daemons' control period (s).
const CONTROL_DT: f64 = sim::world::CONTROL_DT;

/// Intervals between the reports of one control loop, as they arrive.
struct Cadence<M: bus::Message> {
    reports: Subscriber<M>,
    last: Option<Instant>,
    deviations_ms: Vec<f64>,
}

impl<M: bus::Message> Cadence<M> {
    fn new(node: &Node, key: &str) -> Result<Self> {
        Ok(Self {
            reports: node.subscriber(key, Delivery::Fifo(4096))?,
            last: None,
            deviations_ms: Vec::new(),
        })
    }

    fn take_in(&mut self) {
        for r in self.reports.drain() {
            if let Some(last) = self.last {
                let interval = r.arrived.saturating_duration_since(last).as_secs_f64();
                self.deviations_ms.push((interval - CONTROL_DT).abs() * 1e3);
            }
            self.last = Some(r.arrived);
        }
    }

    /// A gap between episodes (the operator resetting) is not jitter.
    fn restart(&mut self) {
        self.reports.drain();
        self.last = None;
    }
}

/// A wall-clock evaluation session.
pub struct Session {
    processes: Running,
    alive: AliveWatch,
    episodes: EpisodeOperator,
    chunks: Subscriber<ActionChunk>,
    recorded: Subscriber<Status>,
    executor_status: Newest<Status>,
    base: Newest<BaseState>,
    arm: Newest<ArmState>,
    sim_cadence: Cadence<ArmState>,
    arm_cadence: Cadence<ArmState>,
    base_cadence: Cadence<BaseState>,
    /// Inference latency of every chunk seen (ms).
    latencies_ms: Vec<f64>,
    _alive: bus::liveliness::AliveToken,
}

impl Session {
    /// Starts every process on the wall clock and waits until all are up.
    pub fn start(args: &EvalArgs, ckpt: &Checkpoint) -> Result<Self> {
        let logs = args.out.join("logs");
        let (mut processes, session) = crate::distributed::start(args, &ckpt.meta.config, &logs)?;
        let node = processes
            .join_when_up(EVAL_NODE, &session, START_LIMIT)
            .context("connecting to the simulator's router")?;
        let keys = node.keys().clone();
        let alive = node.watch_alive()?;
        processes.wait_until_up(&alive, START_LIMIT)?;
        tracing::info!("distributed stack up on the wall clock");
        Ok(Self {
            processes,
            chunks: node.subscriber(&keys.policy_chunk(), Delivery::Fifo(64))?,
            recorded: node.subscriber(
                &keys.status(replay::recorder::NODE_NAME)?,
                Delivery::Fifo(64),
            )?,
            executor_status: newest(&node, &keys.status(executor::node::NODE_NAME)?)?,
            base: newest(&node, &keys.base_state())?,
            arm: newest(&node, &keys.arm_state())?,
            sim_cadence: Cadence::new(&node, &keys.hw("arm", "state")?)?,
            arm_cadence: Cadence::new(&node, &keys.arm_state())?,
            base_cadence: Cadence::new(&node, &keys.base_state())?,
            latencies_ms: Vec::new(),
            _alive: node.declare_alive()?,
            alive,
            episodes: EpisodeOperator::new(node, &args.scenes.task.to_string(), 0)?,
        })
    }

    fn counters(&mut self) -> Counters {
        executor_counters(&mut self.executor_status)
    }

    /// The session's wall-clock figures so far.
    fn timing(&mut self) -> WallClockTiming {
        let values = self
            .executor_status
            .get()
            .map(|s| s.values.clone())
            .unwrap_or_default();
        let mut jitter_ms = BTreeMap::new();
        for (name, deviations) in [
            ("sim", &self.sim_cadence.deviations_ms),
            ("arm", &self.arm_cadence.deviations_ms),
            ("base", &self.base_cadence.deviations_ms),
        ] {
            if let Some(p) = Percentiles::of(deviations) {
                jitter_ms.insert(name.to_string(), p);
            }
        }
        WallClockTiming {
            obs_to_action_ms: executor::timing::percentiles_from_status(&values, "obs_to_action"),
            lateness_ms: executor::timing::percentiles_from_status(&values, "lateness"),
            tool_jerk_mm: executor::timing::PathJerk::from_status(&values),
            jitter_ms,
        }
    }

    fn take_in_cadences(&mut self) {
        self.sim_cadence.take_in();
        self.arm_cadence.take_in();
        self.base_cadence.take_in();
    }

    fn judge(&self) -> Result<SimEpisode> {
        self.episodes
            .judge(Duration::from_secs(10))
            .map_err(|e| anyhow::anyhow!("judging the episode: {e}"))?
            .context("the simulator does not judge episodes")
    }
}

impl Rollouts for Session {
    /// One rollout on scene `seed` on the wall clock, recorded to `out/episode_seed_<seed>.rrd`.
    fn episode(&mut self, args: &EvalArgs, seed: u64) -> Result<EpisodeResult> {
        self.episodes
            .reset(seed, Duration::from_secs(10))
            .map_err(|e| anyhow::anyhow!("resetting the scene: {e}"))?;
        let recording = episode_path(&args.out, seed);
        if recording.exists() {
            std::fs::remove_file(&recording)
                .with_context(|| format!("removing the old {}", recording.display()))?;
        }
        self.chunks.drain();
        self.sim_cadence.restart();
        self.arm_cadence.restart();
        self.base_cadence.restart();
        self.episodes
            .start("policy")
            .map_err(|e| anyhow::anyhow!("starting the episode: {e}"))?;
        let started = Instant::now();
        let period = Duration::from_secs_f64(POLICY_DT);
        let (mut digest, mut chunks, mut steps) = (EpisodeDigest::new(), 0, 0);
        let mut lost = None;
        let judged = loop {
            std::thread::sleep(
                (started + period * (steps as u32 + 1)).saturating_duration_since(Instant::now()),
            );
            steps += 1;
            self.take_in_cadences();
            for c in self.chunks.drain() {
                chunks += 1;
                self.latencies_ms.push(c.msg.inference_latency_s * 1e3);
            }
            if let (Some(b), Some(a)) = (self.base.get().cloned(), self.arm.get().cloned()) {
                digest.add_values(&bus::layout::observation_state(&b, &a));
            }
            // The simulator (the robot and its router), a daemon or the recorder gone ends the evaluation,
            // naming it; the policy server or the executor gone fails this episode only.
            self.processes.check_all_but(&motion_node_names())?;
            if let Some(node) = lost_motion_node(&self.alive) {
                std::thread::sleep(Duration::from_secs_f64(LOST_WATCH_S));
                self.processes.check_all_but(&motion_node_names())?;
                lost = Some((node, robot_holding(&mut self.base, &mut self.arm)));
                break self.judge().ok();
            }
            // The simulator may die between the check above and the judge's query: say so, not that it
            // did not judge.
            let judged = self.judge();
            let judged = self
                .processes
                .unless_one_exited(&motion_node_names(), judged)?;
            if judged.success || judged.timed_out {
                break Some(judged);
            }
        };
        let failure = lost.map(|(node, _)| node.failure());
        let success = failure.is_none() && judged.as_ref().is_some_and(|j| j.success);
        let elapsed_s = judged
            .as_ref()
            .map_or(started.elapsed().as_secs_f64(), |j| j.elapsed_s);
        let (grasps, max_cube_lift_m) = judged
            .as_ref()
            .map_or((0, 0.0), |j| (j.grasps, j.max_cube_lift_m));
        let verdict = verdict(failure.as_deref(), success);
        self.episodes
            .end(success, &verdict)
            .map_err(|e| anyhow::anyhow!("ending the episode: {e}"))?;
        let recording = recording_of(&self.recorded, self.episodes.control().index())?;
        if let Some((node, _)) = lost {
            self.processes.restart(node.name)?;
            anyhow::ensure!(
                self.alive.wait_for(node.name, true, START_LIMIT),
                "{} did not come back within {START_LIMIT:?}",
                node.what
            );
        }
        Ok(EpisodeResult {
            seed,
            success,
            steps,
            elapsed_s,
            chunks,
            grasps,
            max_cube_lift_m,
            digest: digest.hex(),
            recording,
            failure,
            robot_held: lost.map(|(_, held)| held),
        })
    }

    fn finish(&mut self) -> Measured {
        Measured {
            counters: self.counters(),
            latencies_ms: std::mem::take(&mut self.latencies_ms),
            wall_clock: Some(self.timing()),
        }
    }
}
