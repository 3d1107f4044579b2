//! Which action of which chunk is due now (`docs/spec/stack.md` section 4).
//!
//! A chunk's action k is due at `stamp + (k - (n_obs_steps - 1)) * dt`: the first n_obs_steps - 1 rows are
//! the past the policy already saw, row n_obs_steps - 1 is "now" at the observation's stamp. The executor
//! plays, at each tick, the newest action whose due time has passed, so inference latency skips stale
//! actions by itself. Rows past `n_obs_steps - 1 + n_action_steps` are a reserve played only when the next
//! chunk is late; past the horizon the queue is dry (an underrun), and nothing is sent, so the daemons'
//! watchdogs hold the robot if the policy stays silent.

use bus::layout::ACTION_DIM;
use bus::msg::tidybot_msgs::ActionChunk;
use bus::time::Time;
use serde::Serialize;

/// Why a chunk was refused (counted and reported; the previous chunk stays in charge).
#[derive(Debug, Clone, PartialEq)]
pub enum Refusal {
    /// Wrong shape, a non-finite value, or a non-positive dt.
    Malformed(String),
    /// Older than (or as old as) the chunk being played.
    OutOfOrder,
    /// Every action it holds is already past due.
    Stale,
    /// Stamped further ahead of the robot's clock than any observation can be (a wrong clock, or a forged
    /// chunk): taken in charge, it would make every real chunk after it look out of order.
    FromTheFuture,
}

/// How far ahead of the executor's clock a chunk's stamp may be (s): a chunk is computed from an observation
/// already taken.
pub use bus::time::MAX_AHEAD_S;
/// The shortest and longest row period a chunk may have (s).
pub const MIN_DT_S: f64 = 1e-3;
pub const MAX_DT_S: f64 = 10.0;

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::Malformed(m) => write!(f, "malformed chunk: {m}"),
            Refusal::OutOfOrder => write!(f, "chunk older than the one being played"),
            Refusal::Stale => write!(f, "every action of the chunk is past due"),
            Refusal::FromTheFuture => write!(
                f,
                "chunk stamped more than {MAX_AHEAD_S} s ahead of the robot's clock"
            ),
        }
    }
}

/// What the executor has done so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct Counters {
    pub chunks_accepted: u64,
    pub chunks_refused: u64,
    /// Actions sent to the daemons.
    pub actions_played: u64,
    /// Actions whose due time passed before they could be played (inference latency, a late tick).
    pub actions_skipped: u64,
    /// Ticks played from a chunk's reserve (past n_action_steps) because the next chunk was late.
    pub reserve_ticks: u64,
    /// Ticks with no action due: the chunk ran out before the next arrived.
    pub underruns: u64,
    /// Chunks that arrived while the previous one still had un-played actions in its executed part.
    pub overlaps: u64,
}

impl Counters {
    /// The counters as the executor's status message carries them (a missing one reads 0).
    pub fn from_status(values: &[bus::msg::diagnostic_msgs::KeyValue]) -> Self {
        let value = |key: &str| {
            values
                .iter()
                .find(|kv| kv.key == key)
                .and_then(|kv| kv.value.parse().ok())
                .unwrap_or(0)
        };
        Self {
            chunks_accepted: value("chunks_accepted"),
            chunks_refused: value("chunks_refused"),
            actions_played: value("actions_played"),
            actions_skipped: value("actions_skipped"),
            reserve_ticks: value("reserve_ticks"),
            underruns: value("underruns"),
            overlaps: value("overlaps"),
        }
    }
}

impl std::ops::AddAssign for Counters {
    fn add_assign(&mut self, c: Counters) {
        self.chunks_accepted += c.chunks_accepted;
        self.chunks_refused += c.chunks_refused;
        self.actions_played += c.actions_played;
        self.actions_skipped += c.actions_skipped;
        self.reserve_ticks += c.reserve_ticks;
        self.underruns += c.underruns;
        self.overlaps += c.overlaps;
    }
}

/// One action to play now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DueAction {
    pub action: [f32; ACTION_DIM],
    /// Row of the chunk.
    pub index: usize,
    /// When it was due.
    pub due: Time,
    /// Stamp of the chunk it comes from (the observation it was computed from).
    pub chunk_stamp: Time,
    /// Whether it is the first row played of its chunk: its play time minus `chunk_stamp` is the
    /// observation-to-action latency.
    pub first_of_chunk: bool,
}

struct Playing {
    stamp: Time,
    n_obs: usize,
    dt: f64,
    actions: Vec<[f32; ACTION_DIM]>,
    /// The next row that may be played (rows before it were played or skipped).
    next: usize,
    /// Whether a row of it was played.
    played_any: bool,
}

impl Playing {
    fn due(&self, k: usize) -> Time {
        let offset = k as f64 - (self.n_obs as f64 - 1.0);
        Time::from_nanos(self.stamp.as_nanos() + (offset * self.dt * 1e9).round() as i64)
    }

    /// The executable row due exactly at `t` (on this chunk's grid, within a millisecond), if it has one.
    fn row_due_at(&self, t: Time) -> Option<[f32; ACTION_DIM]> {
        let periods = t.seconds_since(self.stamp) / self.dt;
        let k = self.n_obs as f64 - 1.0 + periods.round();
        let on_grid = (periods - periods.round()).abs() * self.dt < 1e-3;
        (on_grid && k >= self.n_obs as f64 - 1.0 && (k as usize) < self.actions.len())
            .then(|| self.actions[k as usize])
    }

    /// The newest row due at `now` (None before the first executable row is due).
    fn newest_due(&self, now: Time) -> Option<usize> {
        let first = self.n_obs - 1;
        // Half a microsecond of slack so a tick exactly on a due time plays it despite rounding.
        let elapsed = now.seconds_since(self.stamp) + 5e-7;
        if elapsed < 0.0 {
            return None;
        }
        Some(first + (elapsed / self.dt).floor() as usize)
    }
}

/// The chunk being played and the counters.
pub struct ChunkSchedule {
    n_action_steps: usize,
    playing: Option<Playing>,
    counters: Counters,
    /// Rows of a new chunk blended with the one it replaced (0: plain switching, the default).
    blend_rows: usize,
    /// The chunk replaced last, while its rows are blended into the new one's.
    replaced: Option<Playing>,
    /// Rows of the new chunk blended so far.
    blended: usize,
}

impl ChunkSchedule {
    /// `n_action_steps`: rows of a chunk played before the next chunk is expected (the rest is a reserve).
    pub fn new(n_action_steps: usize) -> Self {
        Self {
            n_action_steps: n_action_steps.max(1),
            playing: None,
            counters: Counters::default(),
            blend_rows: 0,
            replaced: None,
            blended: 0,
        }
    }

    /// Blends the first `rows` rows a new chunk plays with the rows the chunk it replaced had for the same
    /// instants, the new one's weight rising linearly (`(i + 1) / (rows + 1)` for its i-th row): LeRobot's
    /// weighted blending at chunk boundaries. 0 switches plainly.
    pub fn with_blending(mut self, rows: usize) -> Self {
        self.blend_rows = rows;
        self
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Stamp of the chunk in charge.
    pub fn current_stamp(&self) -> Option<Time> {
        self.playing.as_ref().map(|p| p.stamp)
    }

    /// Rows of the executed part (before the reserve) still to play; 0 with no chunk.
    pub fn executed_rows_left(&self) -> usize {
        self.playing.as_ref().map_or(0, |p| {
            (p.n_obs - 1 + self.n_action_steps)
                .min(p.actions.len())
                .saturating_sub(p.next)
        })
    }

    /// Forgets the chunk in charge (episode end, e-stop, controller change).
    pub fn clear(&mut self) {
        self.playing = None;
        self.replaced = None;
    }

    /// Takes a new chunk in charge from its first due row, or refuses it (the old one stays in charge).
    pub fn accept(&mut self, chunk: &ActionChunk, now: Time) -> Result<(), Refusal> {
        let result = self.try_accept(chunk, now);
        match result {
            Ok(()) => self.counters.chunks_accepted += 1,
            Err(_) => self.counters.chunks_refused += 1,
        }
        result
    }

    fn try_accept(&mut self, chunk: &ActionChunk, now: Time) -> Result<(), Refusal> {
        let malformed = |m: String| Err(Refusal::Malformed(m));
        if chunk.action_dim as usize != ACTION_DIM {
            return malformed(format!(
                "action_dim {}, expected {ACTION_DIM}",
                chunk.action_dim
            ));
        }
        let horizon = chunk.horizon as usize;
        if chunk.actions.len() != horizon * ACTION_DIM {
            return malformed(format!(
                "{} values for {horizon} x {ACTION_DIM}",
                chunk.actions.len()
            ));
        }
        if chunk.n_obs_steps == 0 || chunk.n_obs_steps as usize > horizon {
            return malformed(format!(
                "n_obs_steps {} with horizon {horizon}",
                chunk.n_obs_steps
            ));
        }
        // A row period outside what any robot runs at (1e-300 s, 1e300 s) would overflow the due times.
        if !(chunk.dt.is_finite() && (MIN_DT_S..=MAX_DT_S).contains(&chunk.dt)) {
            return malformed(format!(
                "dt {} s outside {MIN_DT_S}..={MAX_DT_S} s",
                chunk.dt
            ));
        }
        if let Some(v) = chunk.actions.iter().find(|v| !v.is_finite()) {
            return malformed(format!("non-finite action value {v}"));
        }
        let stamp = chunk.header.stamp;
        if stamp.seconds_since(now) > MAX_AHEAD_S {
            return Err(Refusal::FromTheFuture);
        }
        if let Some(p) = &self.playing {
            if stamp <= p.stamp {
                return Err(Refusal::OutOfOrder);
            }
        }
        let actions: Vec<[f32; ACTION_DIM]> = chunk
            .actions
            .chunks_exact(ACTION_DIM)
            .map(|r| r.try_into().expect("chunks_exact"))
            .collect();
        let incoming = Playing {
            stamp,
            n_obs: chunk.n_obs_steps as usize,
            dt: chunk.dt,
            actions,
            next: chunk.n_obs_steps as usize - 1,
            played_any: false,
        };
        if incoming
            .newest_due(now)
            .is_some_and(|k| k >= incoming.actions.len())
        {
            return Err(Refusal::Stale);
        }
        if self.executed_rows_left() > 0 {
            self.counters.overlaps += 1;
        }
        self.replaced = self.playing.replace(incoming);
        self.blended = 0;
        Ok(())
    }

    /// The action to play at `now`, if any; rows passed over since the last tick count as skipped.
    pub fn tick(&mut self, now: Time) -> Option<DueAction> {
        let reserve_from = self.n_action_steps;
        let Some(p) = self.playing.as_mut() else {
            self.counters.underruns += 1;
            return None;
        };
        let k = p.newest_due(now)?;
        if k < p.next {
            // This row was already played at an earlier tick in the same period.
            return None;
        }
        if k >= p.actions.len() {
            self.counters.actions_skipped += (p.actions.len().saturating_sub(p.next)) as u64;
            p.next = p.actions.len();
            self.counters.underruns += 1;
            return None;
        }
        self.counters.actions_skipped += (k - p.next) as u64;
        p.next = k + 1;
        self.counters.actions_played += 1;
        if k >= p.n_obs - 1 + reserve_from {
            self.counters.reserve_ticks += 1;
        }
        let first_of_chunk = !p.played_any;
        p.played_any = true;
        let due = p.due(k);
        let mut action = p.actions[k];
        if self.blended < self.blend_rows {
            if let Some(old) = self.replaced.as_ref().and_then(|r| r.row_due_at(due)) {
                self.blended += 1;
                let weight = self.blended as f32 / (self.blend_rows + 1) as f32;
                action = bus::layout::blend_actions(&old, &action, weight);
            }
        }
        Some(DueAction {
            action,
            index: k,
            due,
            chunk_stamp: p.stamp,
            first_of_chunk,
        })
    }

    /// The next instant after `now` on the period grid of the chunk in charge (its rows' due times, and
    /// after its last row the periods it would have gone on to): when a wall-clock executor next plays or
    /// counts an underrun. None with no chunk in charge.
    pub fn next_period_after(&self, now: Time) -> Option<Time> {
        let p = self.playing.as_ref()?;
        let elapsed = now.seconds_since(p.stamp);
        let periods = if elapsed < 0.0 {
            0.0
        } else {
            (elapsed / p.dt + 5e-6).floor() + 1.0
        };
        Some(Time::from_nanos(
            p.stamp.as_nanos() + (periods * p.dt * 1e9).round() as i64,
        ))
    }
}

#[cfg(test)]
mod tests;
