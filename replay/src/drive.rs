//! `replay run --bus`: a recorded episode's actions played to the robot over the bus, as controller
//! `replay`, through the same episode protocol as any other controller: reset the scene (where a simulator
//! serves it), START, one action per policy period on the wall clock, the last one held until the
//! simulator's verdict (or for a second on a real robot), END.

use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use bus::episode::EpisodeOperator;
use bus::layout::ActionTargets;
use bus::lockstep::{ticks_per_period, Lockstep, Newest};
use bus::msg::tidybot_msgs::{ArmCommand, ArmState, BaseCommand, BaseState, SimTick};
use bus::{Delivery, Node, Qos};

use crate::review::{recorded_episode, RunOutcome};

/// The controller (and node) name the daemons obey during the replay.
pub const CONTROLLER: &str = "replay";
/// Actions go out at the recording's rate.
const PERIOD: Duration = Duration::from_millis((bus::layout::POLICY_DT * 1000.0) as u64);
/// Without a simulator's verdict, the last action's targets are held this long (repeated: the daemons'
/// watchdog wants them).
const SETTLE: Duration = Duration::from_secs(1);
/// How long a simulator may take to answer a judgement.
const JUDGE_LIMIT: Duration = Duration::from_secs(2);
/// Longest wall-clock wait for a simulator tick.
const TICK_LIMIT: Duration = Duration::from_secs(60);
/// How long the daemons may take to show up.
const DAEMONS_LIMIT: Duration = Duration::from_secs(30);

/// Where the policy periods come from: the wall clock (a real robot, `sim serve` on the wall clock) or the
/// simulator's ticks (`--lockstep`: the replay answers every tick, so a loaded machine changes nothing).
enum Pacer {
    Wall {
        due: Instant,
    },
    Lockstep {
        lockstep: Box<Lockstep>,
        /// The tick being worked between (the simulator waits for our answer to it).
        held: SimTick,
    },
}

impl Pacer {
    fn new(node: &Node, lockstep: bool) -> Result<Self> {
        if !lockstep {
            return Ok(Pacer::Wall {
                due: Instant::now(),
            });
        }
        let lockstep = Box::new(Lockstep::new(node)?);
        let held = lockstep.next_tick(TICK_LIMIT).context(
            "no simulator tick (is `sim serve --clock sim --lockstep ...,replay` running?)",
        )?;
        Ok(Pacer::Lockstep { lockstep, held })
    }

    /// Waits for the start of the next policy period.
    fn next_period(&mut self) -> Result<()> {
        match self {
            Pacer::Wall { due } => {
                *due += PERIOD;
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
            }
            Pacer::Lockstep { lockstep, held } => loop {
                lockstep.ack(held)?;
                *held = lockstep
                    .next_tick(TICK_LIMIT)
                    .context("the simulator stopped ticking")?;
                if held.tick % ticks_per_period(PERIOD.as_secs_f64(), held.dt) == 0 {
                    return Ok(());
                }
            },
        }
        Ok(())
    }
}

/// Plays episode `index` of `dataset` on scene `seed` over `node`'s session (node name [`CONTROLLER`]),
/// paced by the wall clock or, with `lockstep`, by the simulator's ticks.
pub fn run_on_bus(
    dataset: &std::path::Path,
    index: usize,
    seed: u64,
    node: Node,
    lockstep: bool,
) -> Result<RunOutcome> {
    let recorded = recorded_episode(dataset, index)?;
    let (task, actions) = (recorded.task, &recorded.actions);
    let last = *actions.last().context("the episode has no actions")?;
    let node = if lockstep {
        let clock = bus::sim_clock::SimClock::follow(&node)?;
        node.with_clock(clock)
    } else {
        node
    };
    let keys = node.keys().clone();
    let mut base_state =
        Newest::new(node.subscriber::<BaseState>(&keys.base_state(), Delivery::Latest(1))?);
    let mut arm_state =
        Newest::new(node.subscriber::<ArmState>(&keys.arm_state(), Delivery::Latest(1))?);
    let base = node.publisher::<BaseCommand>(&keys.base_cmd_from(CONTROLLER)?, Qos::COMMAND)?;
    let arm = node.publisher::<ArmCommand>(&keys.arm_cmd_from(CONTROLLER)?, Qos::COMMAND)?;
    // The daemons obey a controller only while it is alive.
    let _alive = node.declare_alive()?;
    let watch = node.watch_alive()?;
    for daemon in ["base", "arm"] {
        if !watch.wait_for(daemon, true, DAEMONS_LIMIT) {
            bail!("the {daemon} daemon is not up (waited {DAEMONS_LIMIT:?} for <robot>/alive/{daemon})");
        }
    }
    // Running daemons report their state: then they are subscribed to the episode events and the commands.
    let deadline = Instant::now() + DAEMONS_LIMIT;
    while base_state.get().is_none() || arm_state.get().is_none() {
        if Instant::now() > deadline {
            bail!("the daemons are alive but report no state");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut pacer = Pacer::new(&node, lockstep)?;
    let mut operator = EpisodeOperator::new(node, &task.to_string(), seed)?;
    fn error(what: &'static str) -> impl Fn(String) -> anyhow::Error {
        move |e| anyhow::anyhow!("{what}: {e}")
    }
    // Between two ticks when lock-stepped: the scene, then the handover.
    operator
        .reset(seed, Duration::from_secs(5))
        .map_err(error("resetting the scene"))?;
    operator
        .start(CONTROLLER)
        .map_err(error("starting the episode"))?;
    let started = Instant::now();
    let send = |action: &[f32; 13]| -> Result<()> {
        let (mut b, mut a) = ActionTargets::from_action(action).commands(CONTROLLER);
        base.publish(&mut b).context("sending the base command")?;
        arm.publish(&mut a).context("sending the arm command")?;
        Ok(())
    };
    let mut tracking = Tracking::default();
    for (action, state) in actions.iter().zip(&recorded.states) {
        pacer.next_period()?;
        if let (Some(b), Some(a)) = (base_state.get(), arm_state.get()) {
            let now = bus::layout::observation_state(b, a);
            tracing::debug!(
                "base, tool now {:.3?} recorded {:.3?}",
                &now[..6],
                &state[..6]
            );
            tracking.add(&now, state);
        }
        send(action)?;
    }
    // As in the in-process replay, the last targets hold until the simulator's verdict (success or its time
    // limit); on a real robot, for SETTLE.
    let mut held = Duration::ZERO;
    let judged = loop {
        pacer.next_period()?;
        send(&last)?;
        held += PERIOD;
        let judged = operator
            .judge(JUDGE_LIMIT)
            .map_err(error("judging the episode"))?;
        match judged {
            Some(j) if j.success || j.timed_out => break Some(j),
            None if held >= SETTLE => break None,
            _ => {}
        }
    };
    let (success, elapsed_s) = match &judged {
        Some(j) => (j.success, j.elapsed_s),
        None => (false, started.elapsed().as_secs_f64()),
    };
    let detail = match &judged {
        Some(_) => "replayed; judged by the simulator",
        None => "replayed (nobody judges a real robot)",
    };
    operator
        .end(success, detail)
        .map_err(error("ending the episode"))?;
    Ok(RunOutcome {
        episode: index,
        task,
        seed,
        actions: actions.len(),
        success,
        judged: judged.is_some(),
        elapsed_s,
        base_error_m: Some(tracking.base_m),
        tool_error_m: Some(tracking.tool_m),
    })
}

/// How far the robot was from the recorded states while the actions played (the largest deviation): the
/// replay is open loop, so this says whether the robot reproduced the recording.
#[derive(Debug, Default)]
struct Tracking {
    base_m: f64,
    tool_m: f64,
}

impl Tracking {
    fn add(&mut self, now: &[f64; bus::layout::STATE_DIM], recorded: &[f32]) {
        let distance = |range: std::ops::Range<usize>| {
            range
                .map(|i| (now[i] - recorded[i] as f64).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        self.base_m = self.base_m.max(distance(0..2));
        self.tool_m = self.tool_m.max(distance(3..6));
    }
}
