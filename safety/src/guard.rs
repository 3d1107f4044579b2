//! The safety decisions a daemon makes every control step, in one place so both daemons make them the same
//! way: is this command from the controller, and must the robot stop now (and why).

use std::collections::BTreeMap;
use std::path::Path;

use bus::msg::tidybot_msgs::EpisodeEvent;
use bus::{BusError, Node, Received, Time};

use crate::{Authority, EStopLatch, EStopRecord, StatusReporter, Watchdog};

/// Why the robot must stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// The e-stop is engaged (until an explicit reset).
    EStop,
    /// The controlling process is gone.
    ControllerLost,
    /// No accepted command for the watchdog period.
    Watchdog,
}

impl Stop {
    /// Its machine-readable name, as status reports say it (`estop`, `controller_lost`, `watchdog`).
    pub fn code(self) -> &'static str {
        match self {
            Stop::EStop => "estop",
            Stop::ControllerLost => "controller_lost",
            Stop::Watchdog => "watchdog",
        }
    }
}

/// Keys counted one by one in [`Guard::newest_per_source`]'s counters; the rest under [`OTHER_KEYS`].
const MAX_COUNTED_KEYS: usize = 32;
const OTHER_KEYS: &str = "(others)";

pub struct Guard {
    authority: Authority,
    estop: EStopLatch,
    /// Reset from an e-stop and no START since: still stopped (ISO 13850: a reset alone restarts nothing).
    awaiting_start: bool,
    watchdog: Watchdog,
    status: StatusReporter,
    /// Commands passed over by [`Guard::newest_per_source`], per key (one source per key, its last
    /// element): the rate limit's counters, so a flood is seen for whose it is.
    superseded: BTreeMap<String, u64>,
}

impl Guard {
    /// `controller`: who is in control until an episode event hands control over. `lockstep`: the
    /// watchdog runs on the driver's (simulated) stamps, else on this process's own monotonic clock.
    /// `estop_file`: where the e-stop latch is also kept on disk.
    pub fn new(
        node: &Node,
        controller: &str,
        command_timeout_s: f64,
        lockstep: bool,
        estop_file: Option<&Path>,
    ) -> Result<Self, BusError> {
        Ok(Self {
            authority: Authority::new(node, controller)?,
            estop: EStopLatch::new(node, estop_file.map(EStopRecord::new))?,
            awaiting_start: false,
            watchdog: if lockstep {
                Watchdog::on_stamps(command_timeout_s)
            } else {
                Watchdog::new(command_timeout_s)
            },
            status: StatusReporter::new(node, 1.0)?,
            superseded: BTreeMap::new(),
        })
    }

    /// Applies episode events (handovers) and returns them; a START or RESET also clears the watchdog, so
    /// nothing moves in a new episode before its first command. A START also ends the wait after an e-stop
    /// reset.
    pub fn poll_events(&mut self) -> Vec<EpisodeEvent> {
        let events = self.authority.poll();
        if events
            .iter()
            .any(|e| e.kind == EpisodeEvent::START || e.kind == EpisodeEvent::RESET)
        {
            self.watchdog.clear();
        }
        if events.iter().any(|e| e.kind == EpisodeEvent::START) {
            self.awaiting_start = false;
        }
        events
    }

    /// Whether a command stamped `stamp` that arrived on `key` and says it is from `source` counts; if not,
    /// says why on the status topic. The key's last element is who sent it, as the router authenticated it
    /// (only that identity may publish there), so a `source` that names anyone else is refused. On the robot's
    /// clock (`now`, the driver's report), a command from the future or older than
    /// [`crate::MAX_COMMAND_AGE_S`] is refused too.
    pub fn admit(&mut self, now: Time, stamp: Time, key: &str, source: &str) -> bool {
        let age = now.seconds_since(stamp);
        if age < -bus::time::MAX_AHEAD_S {
            let message = format!(
                "command from `{source}` stamped {:.3} s ahead of the robot's clock: ignored",
                -age
            );
            self.status.warn(now, "command_from_the_future", &message);
            return false;
        }
        if age > crate::MAX_COMMAND_AGE_S {
            let message = format!(
                "command from `{source}` is {age:.3} s old (at most {} s): ignored",
                crate::MAX_COMMAND_AGE_S
            );
            self.status.warn(now, "stale_command", &message);
            return false;
        }
        if bus::Keys::command_source(key) != Some(source) {
            let message = format!("command on `{key}` says it is from `{source}`: ignored");
            self.status.warn(now, "source_mismatch", &message);
            return false;
        }
        if self.authority.accepts(source) {
            return true;
        }
        let message = format!(
            "command from `{source}` ignored: `{}` is in control",
            self.authority.controller()
        );
        self.status.warn(now, "not_controller", &message);
        false
    }

    /// Of the commands due in one control period, each source's newest (in arrival order): each source is
    /// rate-limited to one command per control period. An older one from the same source would be replaced
    /// by it within the period anyway, so checking it (IK for the arm) is work a flood could bury the loop
    /// in. How many were passed over is said on status (`superseded`; its `count` is of the periods that
    /// passed some over), per source (`from/<source>`: commands since the daemon started, those passed
    /// over here and those the subscriber dropped on arrival, `dropped_on_arrival` by key).
    pub fn newest_per_source<M>(
        &mut self,
        now: Time,
        commands: Vec<Received<M>>,
        dropped_on_arrival: impl FnOnce() -> BTreeMap<String, u64>,
    ) -> Vec<Received<M>> {
        let total = commands.len();
        let mut newest: Vec<Received<M>> = Vec::with_capacity(total);
        for received in commands {
            if let Some(i) = newest.iter().position(|kept| kept.key == received.key) {
                let passed_over = newest.remove(i);
                // Without access control (`--insecure`) any key is possible: the table is bounded and the
                // keys past it are counted together.
                let key = if self.superseded.contains_key(&passed_over.key)
                    || self.superseded.len() < MAX_COUNTED_KEYS
                {
                    passed_over.key
                } else {
                    OTHER_KEYS.to_string()
                };
                *self.superseded.entry(key).or_default() += 1;
            }
            newest.push(received);
        }
        let superseded = total - newest.len();
        if superseded > 0 {
            let message = format!(
                "{superseded} commands superseded within one control period: only each source's newest is taken"
            );
            let mut per_source = BTreeMap::<&str, u64>::new();
            let dropped = dropped_on_arrival();
            for (key, n) in self.superseded.iter().chain(&dropped) {
                *per_source
                    .entry(bus::Keys::command_source(key).unwrap_or(key))
                    .or_default() += n;
            }
            let values = per_source
                .into_iter()
                .map(|(source, n)| bus::msg::diagnostic_msgs::KeyValue {
                    key: format!("from/{source}"),
                    value: n.to_string(),
                })
                .collect();
            self.status.report_values(
                now,
                bus::msg::tidybot_msgs::Status::WARN,
                "superseded",
                &message,
                values,
            );
        }
        newest
    }

    /// A command passed every check.
    pub fn accepted(&mut self, now: Time) {
        self.watchdog.feed(now);
    }

    /// A command failed a check: say why.
    pub fn refused(&mut self, now: Time, code: &str, message: &str) {
        self.status.warn(now, code, message);
    }

    /// Whether the robot must stop now. `moving`: whether it has a goal other than holding still (a robot at
    /// rest needs no watchdog).
    pub fn stop(&mut self, now: Time, moving: bool) -> Option<Stop> {
        if self.estop.poll() {
            self.awaiting_start = true;
            return Some(Stop::EStop);
        }
        if self.awaiting_start {
            // Reset, but nothing restarts until an operator starts an episode again.
            if moving {
                self.status.warn(
                    now,
                    "estop_reset_awaiting_start",
                    "the e-stop was reset: motion resumes only after a new START",
                );
            }
            return Some(Stop::EStop);
        }
        if !moving {
            return None;
        }
        if !self.authority.controller_alive() {
            self.status.warn(
                now,
                Stop::ControllerLost.code(),
                "the controlling process is gone: stopping",
            );
            return Some(Stop::ControllerLost);
        }
        if self.watchdog.expired(now) {
            self.status.warn(
                now,
                Stop::Watchdog.code(),
                "no command within the watchdog period (or no fresh stream since): stopping",
            );
            return Some(Stop::Watchdog);
        }
        None
    }

    pub fn command_age_s(&mut self, now: Time) -> f64 {
        self.watchdog.age_s(now)
    }

    pub fn status(&mut self) -> &mut StatusReporter {
        &mut self.status
    }

    pub fn ignored(&self) -> u64 {
        self.authority.ignored()
    }
}
