//! Logging at an explicit time. The SDK's own clock (`set_time_*`, then `log`) keeps the time of every
//! recording a thread ever logged to in that thread's storage for good (`re_sdk`'s `ThreadInfo`, keyed by
//! recording): a recorder running for hours, one recording per episode, held one more with every episode.
//! Rows stamped here carry their time themselves and leave nothing behind.

use rerun::log::PendingRow;
use rerun::{AsComponents, EntityPath, RecordingStream, TimeCell, TimePoint};

/// A recording at one moment of its two timelines, `step` and `robot_time`.
pub struct At<'a> {
    rec: &'a RecordingStream,
    time: TimePoint,
}

impl<'a> At<'a> {
    pub fn new(rec: &'a RecordingStream, step: i64, robot_time_s: f64) -> Self {
        // Robot time comes from message stamps (whole nanoseconds); `as` saturates what no stamp gives.
        let nanos = (robot_time_s * 1e9).round() as i64;
        let time = TimePoint::from([
            ("step", TimeCell::from_sequence(step)),
            ("robot_time", TimeCell::from_duration_nanos(nanos)),
        ]);
        Self { rec, time }
    }

    /// Logs `what` at `path`, at this moment.
    pub fn log(&self, path: impl Into<EntityPath>, what: &impl AsComponents) {
        let row = PendingRow::from_iter(self.time.clone(), what.as_serialized_batches());
        if !row.components.is_empty() {
            self.rec.record_row(path.into(), row, false);
        }
    }
}
