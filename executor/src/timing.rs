//! How the played rows met the clock: the observation-to-action latency of every chunk (its first row's
//! play time minus the stamp of the observation it was computed from) and every row's lateness (play time
//! minus due time, the executor's own control-period jitter). Kept over a bounded window, reported as
//! percentiles in the executor's status. Beside them, the commanded tool path's jerk: the third difference
//! of the tool positions of consecutive played rows, at chunk switches (within two rows of a chunk's first
//! row) against within chunks, to see whether switching chunks jolts the arm.

use std::collections::VecDeque;

use bus::percentiles::Percentiles;

use crate::schedule::DueAction;
use jerk::JerkWindow;
use ranked::{quantize, RankedWindow};

mod jerk;
mod ranked;

/// Samples kept per series: hours of playing at 10 Hz before the oldest are forgotten.
const WINDOW: usize = 100_000;
/// Times are kept in whole microseconds: the status prints milliseconds to three decimals.
const TIME_UNIT_S: f64 = 1e-6;
/// Jerks in millionths of a millimetre (the status prints four decimals).
const JERK_UNIT_MM: f64 = 1e-6;

#[derive(Debug, Clone)]
pub struct PlayTiming {
    obs_to_action: RankedWindow,
    lateness: RankedWindow,
    /// Tool positions of the last rows played in this episode (the newest last), and whether each was a
    /// chunk's first.
    recent: VecDeque<([f64; 3], bool)>,
    /// Per row played with three before it in its episode: |third difference| (quantised), at chunk
    /// switches or within chunks.
    jerk: JerkWindow,
}

impl Default for PlayTiming {
    fn default() -> Self {
        Self {
            obs_to_action: RankedWindow::new(WINDOW),
            lateness: RankedWindow::new(WINDOW),
            recent: VecDeque::with_capacity(4),
            jerk: JerkWindow::new(WINDOW),
        }
    }
}

/// An empty deque whose whole capacity is allocated and written now, so that the executor holds from its
/// start the memory it will hold after hours (a soak sees no growth as the windows fill).
fn preallocated<T: Clone + Default>(capacity: usize) -> VecDeque<T> {
    let mut series = VecDeque::with_capacity(capacity);
    series.resize(capacity, T::default());
    series.clear();
    series
}

impl PlayTiming {
    /// A new episode: the tool path starts again.
    pub fn restart_path(&mut self) {
        self.recent.clear();
    }

    /// Notes one row played at `played_s` (seconds on the robot clock).
    pub fn played(&mut self, due: &DueAction, played_s: f64) {
        self.note_path(&due.action, due.first_of_chunk);
        let late_s = played_s - due.due.as_secs_f64();
        self.lateness.push(quantize(late_s, TIME_UNIT_S));
        if due.first_of_chunk {
            let latency_s = played_s - due.chunk_stamp.as_secs_f64();
            self.obs_to_action.push(quantize(latency_s, TIME_UNIT_S));
        }
    }

    fn note_path(&mut self, action: &[f32; bus::layout::ACTION_DIM], switch: bool) {
        let p = bus::layout::ActionTargets::from_action(action).tool_position;
        if self.recent.len() == 4 {
            self.recent.pop_front();
        }
        self.recent.push_back((p, switch));
        if switch {
            self.jerk.switch();
        }
        if self.recent.len() < 4 {
            return;
        }
        let q: [[f64; 3]; 4] = std::array::from_fn(|i| self.recent[i].0);
        let third: f64 = (0..3)
            .map(|i| (q[3][i] - 3.0 * q[2][i] + 3.0 * q[1][i] - q[0][i]).powi(2))
            .sum::<f64>()
            .sqrt();
        let since_switch = self
            .recent
            .iter()
            .rev()
            .position(|r| r.1)
            .unwrap_or(usize::MAX);
        self.jerk
            .push(quantize(third * 1e3, JERK_UNIT_MM), since_switch);
    }

    /// Mean |third difference| of the commanded tool path (mm per row^3) at chunk switches and within
    /// chunks, and the peak at switches; None until both have samples.
    pub fn jerk_mm(&self) -> Option<PathJerk> {
        let (at_switches, within_chunks, peak) = self.jerk.summary()?;
        Some(PathJerk {
            at_switches: at_switches * JERK_UNIT_MM,
            within_chunks: within_chunks * JERK_UNIT_MM,
            peak_at_switches: peak as f64 * JERK_UNIT_MM,
            rows: self.jerk.len(),
        })
    }

    /// Observation-to-action latency (ms) over the chunks played so far.
    pub fn obs_to_action_ms(&self) -> Option<Percentiles> {
        self.obs_to_action.tally().percentiles(TIME_UNIT_S * 1e3)
    }

    /// Lateness of the played rows behind their due times (ms).
    pub fn lateness_ms(&self) -> Option<Percentiles> {
        self.lateness.tally().percentiles(TIME_UNIT_S * 1e3)
    }

    /// The status entries (`<series>_<p50|p90|p99|max>_ms`, `<series>_n`); none for an empty series.
    pub fn status_values(&self) -> Vec<(String, String)> {
        let mut values = Vec::new();
        for (name, p) in [
            ("obs_to_action", self.obs_to_action_ms()),
            ("lateness", self.lateness_ms()),
        ] {
            let Some(p) = p else { continue };
            values.push((format!("{name}_n"), p.n.to_string()));
            for (q, v) in [
                ("p50", p.p50),
                ("p90", p.p90),
                ("p99", p.p99),
                ("max", p.max),
            ] {
                values.push((format!("{name}_{q}_ms"), format!("{v:.3}")));
            }
        }
        if let Some(j) = self.jerk_mm() {
            for (k, v) in [
                ("jerk_at_switches_mm", j.at_switches),
                ("jerk_within_chunks_mm", j.within_chunks),
                ("jerk_peak_at_switches_mm", j.peak_at_switches),
                ("jerk_rows", j.rows as f64),
            ] {
                values.push((k.to_string(), format!("{v:.4}")));
            }
        }
        values
    }
}

/// The commanded tool path's |third difference| (mm per row^3).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PathJerk {
    pub at_switches: f64,
    pub within_chunks: f64,
    pub peak_at_switches: f64,
    /// Rows measured.
    pub rows: usize,
}

impl PathJerk {
    /// As `status_values` wrote it; None if absent.
    pub fn from_status(values: &[bus::msg::diagnostic_msgs::KeyValue]) -> Option<Self> {
        let get = |key: &str| {
            values
                .iter()
                .find(|kv| kv.key == key)
                .and_then(|kv| kv.value.parse::<f64>().ok())
        };
        Some(Self {
            at_switches: get("jerk_at_switches_mm")?,
            within_chunks: get("jerk_within_chunks_mm")?,
            peak_at_switches: get("jerk_peak_at_switches_mm")?,
            rows: get("jerk_rows")? as usize,
        })
    }
}

/// The percentiles of `series` as `status_values` wrote them into a status message; None if absent.
pub fn percentiles_from_status(
    values: &[bus::msg::diagnostic_msgs::KeyValue],
    series: &str,
) -> Option<Percentiles> {
    let get = |suffix: &str| {
        let key = format!("{series}_{suffix}");
        values
            .iter()
            .find(|kv| kv.key == key)
            .and_then(|kv| kv.value.parse::<f64>().ok())
    };
    Some(Percentiles {
        n: get("n")? as usize,
        p50: get("p50_ms")?,
        p90: get("p90_ms")?,
        p99: get("p99_ms")?,
        max: get("max_ms")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use bus::time::Time;

    #[test]
    fn a_series_holds_its_whole_window_from_the_start_and_never_grows() {
        let mut series = RankedWindow::new(WINDOW);
        let capacity = series.capacity();
        assert!(series.tally().is_empty() && capacity >= WINDOW);
        for i in 0..WINDOW as i64 + 10 {
            series.push(i % 1000);
        }
        assert_eq!(series.capacity(), capacity, "reallocated");
        assert_eq!(series.tally().len(), WINDOW);
        // The oldest went first: 0..=9 once fewer than the other values.
        let p = series.tally().percentiles(1.0).unwrap();
        assert_eq!((p.n, p.max), (WINDOW, 999.0));
    }

    fn row(due_s: f64, chunk_s: f64, first: bool) -> DueAction {
        DueAction {
            action: [0.0; bus::layout::ACTION_DIM],
            index: 1,
            due: Time::from_secs_f64(due_s),
            chunk_stamp: Time::from_secs_f64(chunk_s),
            first_of_chunk: first,
        }
    }

    #[test]
    fn latency_counts_first_rows_only_and_lateness_every_row() {
        let mut t = PlayTiming::default();
        t.played(&row(10.0, 10.0, true), 10.030);
        t.played(&row(10.1, 10.0, false), 10.102);
        let latency = t.obs_to_action_ms().unwrap();
        assert_eq!(latency.n, 1);
        assert!((latency.p50 - 30.0).abs() < 1e-6);
        let late = t.lateness_ms().unwrap();
        assert_eq!(late.n, 2);
        assert!((late.max - 30.0).abs() < 1e-6);
        let values: Vec<_> = t
            .status_values()
            .into_iter()
            .map(|(key, value)| bus::msg::diagnostic_msgs::KeyValue { key, value })
            .collect();
        let read = percentiles_from_status(&values, "obs_to_action").unwrap();
        assert_eq!((read.n, read.p99), (1, 30.0));
        assert!(percentiles_from_status(&values, "missing").is_none());
    }

    #[test]
    fn a_jolt_at_a_switch_counts_at_switches_not_within_chunks() {
        let mut t = PlayTiming::default();
        let mut play = |x: f32, first: bool| {
            let mut r = row(0.0, 0.0, first);
            r.action = bus::layout::ActionTargets {
                base: [0.0; 3],
                tool_position: [f64::from(x), 0.0, 0.0],
                tool_quaternion: [0.0, 0.0, 0.0, 1.0],
                gripper: 0.0,
            }
            .to_action();
            t.played(&r, 0.0);
        };
        // A steady glide of 1 mm per row, a 10 mm jump at the second chunk's first row, then steady again.
        for k in 0..10 {
            play(k as f32 * 1e-3, k == 0);
        }
        for k in 10..20 {
            play(k as f32 * 1e-3 + 0.01, k == 10);
        }
        let j = t.jerk_mm().unwrap();
        assert!(j.within_chunks < 1e-3, "{j:?}");
        assert!(j.peak_at_switches > 9.9, "{j:?}");
        let values: Vec<_> = t
            .status_values()
            .into_iter()
            .map(|(key, value)| bus::msg::diagnostic_msgs::KeyValue { key, value })
            .collect();
        assert_eq!(PathJerk::from_status(&values).unwrap().rows, j.rows);
    }
}
