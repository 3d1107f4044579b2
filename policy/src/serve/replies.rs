//! What the policy server says: its answers on `<robot>/policy/info` and its reports on
//! `<robot>/status/policy`, each with the serving values (model, sampler, counts, measured latency).

use bus::msg::diagnostic_msgs::KeyValue;
use bus::msg::tidybot_msgs::Status;

use super::{PolicyServer, NODE_NAME};
use crate::sampler::flag_value;

impl PolicyServer {
    /// What is served and how it goes, as `policy/info` and every status carry it.
    fn values(&self) -> Vec<KeyValue> {
        [
            ("model_id", self.planner.model_id().to_string()),
            ("sampler", flag_value(self.options.sampler)),
            ("initial", flag_value(self.options.initial)),
            ("dtype", self.dtype_name()),
            ("n_obs_steps", self.planner.n_obs_steps().to_string()),
            ("n_action_steps", self.n_action_steps.to_string()),
            ("frames_encoded", self.planner.frames_encoded().to_string()),
            ("chunks_published", self.chunks_published.to_string()),
            (
                "lead_latency_ms",
                format!("{:.1}", self.lead.latency_s() * 1e3),
            ),
        ]
        .map(|(key, value)| KeyValue {
            key: key.into(),
            value,
        })
        .to_vec()
    }

    /// Answers every pending `policy/info` request.
    pub(super) fn answer_info(&self) {
        while let Some(request) = self.info.try_next() {
            let mut reply = Status {
                level: Status::OK,
                node: NODE_NAME.into(),
                code: "info".into(),
                message: format!("serving {}", self.planner.model_id()),
                values: self.values(),
                ..Default::default()
            };
            reply.header.stamp = self.node.clock().now();
            if let Err(e) = request.reply(&reply) {
                tracing::warn!("policy/info reply failed: {e}");
            }
        }
    }

    /// A status on `<robot>/status/policy`.
    pub(super) fn report(&self, level: u8, code: &str, message: &str) {
        let mut status = Status {
            level,
            node: NODE_NAME.into(),
            code: code.into(),
            message: message.into(),
            values: self.values(),
            ..Default::default()
        };
        if let Err(e) = self.status.publish(&mut status) {
            tracing::warn!("status not published: {e}");
        }
    }
}
