use std::collections::BTreeMap;

use bus::msg::diagnostic_msgs::KeyValue;
use bus::msg::tidybot_msgs::Status;
use bus::msg::Header;
use bus::{BusError, Node, Publisher, Qos, Time};

/// Publishes why commands were refused on `<robot>/status/<node>`: every reason the first time, then at most
/// once per `min_interval_s` per reason (with the count so far), so a flood of bad commands cannot flood the
/// status topic.
pub struct StatusReporter {
    node: String,
    publisher: Publisher<Status>,
    min_interval_s: f64,
    counts: BTreeMap<String, (u64, Option<Time>)>,
}

impl StatusReporter {
    pub fn new(node: &Node, min_interval_s: f64) -> Result<Self, BusError> {
        Ok(Self {
            node: node.name().to_string(),
            publisher: node.publisher(&node.keys().status(node.name())?, Qos::COMMAND)?,
            min_interval_s,
            counts: BTreeMap::new(),
        })
    }

    /// Reports `code` (machine-readable) with a message for people.
    pub fn report(&mut self, now: Time, level: u8, code: &str, message: &str) {
        self.report_values(now, level, code, message, Vec::new());
    }

    /// [`Self::report`] with measured values beside the count (e.g. how long a stop took).
    pub fn report_values(
        &mut self,
        now: Time,
        level: u8,
        code: &str,
        message: &str,
        mut values: Vec<KeyValue>,
    ) {
        let entry = self.counts.entry(code.to_string()).or_insert((0, None));
        entry.0 += 1;
        let due = entry
            .1
            .is_none_or(|t| now.seconds_since(t) >= self.min_interval_s);
        if !due {
            return;
        }
        entry.1 = Some(now);
        let mut status = Status {
            header: Header::new(now, ""),
            level,
            node: self.node.clone(),
            code: code.to_string(),
            message: message.to_string(),
            values: {
                values.insert(
                    0,
                    KeyValue {
                        key: "count".into(),
                        value: entry.0.to_string(),
                    },
                );
                values
            },
        };
        if let Err(err) = self.publisher.publish(&mut status) {
            tracing::warn!("cannot publish status: {err}");
        }
    }

    pub fn warn(&mut self, now: Time, code: &str, message: &str) {
        self.report(now, Status::WARN, code, message);
    }

    /// How often `code` was reported.
    pub fn count(&self, code: &str) -> u64 {
        self.counts.get(code).map_or(0, |c| c.0)
    }
}
