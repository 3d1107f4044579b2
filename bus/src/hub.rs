//! Who is on the robot's bus, as its router sees it: every session connected to it, by the identity its
//! certificate names, from the router's own metrics (`crate::metrics`: each per-transport series carries the
//! peer's zid, the common name of the certificate it authenticated with and whether it has disconnected).
//! A router's report (`crate::router_report`, where its node asks: `Node::report_connected`) says this on
//! its status with code [`CODE`], so an operator sees which drivers and daemons are up (and whether a
//! stranger is) without a shell on the robot.

use std::collections::BTreeMap;

use crate::metrics::{parse_labels, split_sample, UNNAMED};
use crate::msg::diagnostic_msgs::KeyValue;
use crate::msg::tidybot_msgs::Status;

/// The status code of a router's list of connected sessions.
pub const CODE: &str = "router_sessions";

/// The sessions connected now: per zid, the identity it authenticated as.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Connected {
    sessions: BTreeMap<String, String>,
}

impl Connected {
    /// From zenoh's OpenMetrics text: every per-transport series of a session still connected.
    pub fn parse(metrics: &str) -> Self {
        let mut sessions = BTreeMap::new();
        for line in metrics.lines().filter(|l| !l.starts_with('#')) {
            let Some((name, labels, _)) = split_sample(line) else {
                continue;
            };
            if !name.contains("per_transport") {
                continue;
            }
            let labels = parse_labels(labels);
            let (Some(zid), false) = (
                labels.get("remote_zid"),
                labels.get("disconnected").is_some_and(|d| d == "true"),
            ) else {
                continue;
            };
            let identity = labels
                .get("remote_cn")
                .filter(|cn| !cn.is_empty())
                .map_or(UNNAMED, String::as_str);
            sessions.insert(zid.clone(), identity.to_string());
        }
        Self { sessions }
    }

    pub fn sessions(&self) -> usize {
        self.sessions.len()
    }

    /// Sessions per identity.
    pub fn identities(&self) -> BTreeMap<String, usize> {
        let mut by = BTreeMap::new();
        for identity in self.sessions.values() {
            *by.entry(identity.clone()).or_default() += 1;
        }
        by
    }

    /// For people: `4 sessions: arm, base, executor (2)`.
    pub fn summary(&self) -> String {
        let names: Vec<String> = self
            .identities()
            .into_iter()
            .map(|(identity, n)| match n {
                1 => identity,
                n => format!("{identity} ({n})"),
            })
            .collect();
        match names.is_empty() {
            true => "no session connected".to_string(),
            false => format!("{} sessions: {}", self.sessions(), names.join(", ")),
        }
    }

    /// The status message: `sessions` (how many), then one `identity/<name>` value per identity with its
    /// session count.
    pub fn status(&self, node: &str) -> Status {
        let mut values = vec![KeyValue {
            key: "sessions".into(),
            value: self.sessions().to_string(),
        }];
        values.extend(self.identities().into_iter().map(|(identity, n)| KeyValue {
            key: format!("identity/{identity}"),
            value: n.to_string(),
        }));
        Status {
            level: Status::OK,
            node: node.into(),
            code: CODE.into(),
            message: self.summary(),
            values,
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// As zenoh 1.10.2 writes them (labels shortened): a router total, then per peer session.
    const METRICS: &str = r#"# TYPE zenoh_rx_network_message_payload_bytes histogram
zenoh_rx_network_message_payload_bytes_count{local_id="95fc",local_whatami="router",message="put"} 60
zenoh_rx_network_message_payload_per_transport_bytes_count{local_id="95fc",message="put",remote_zid="a1",remote_whatami="client",remote_cn="arm",disconnected="false"} 50
zenoh_tx_network_message_payload_per_transport_bytes_count{local_id="95fc",message="put",remote_zid="a1",remote_whatami="client",remote_cn="arm",disconnected="false"} 7
zenoh_rx_network_message_payload_per_transport_bytes_count{local_id="95fc",message="put",remote_zid="b2",remote_cn="executor",disconnected="false"} 3
zenoh_rx_network_message_payload_per_transport_bytes_count{local_id="95fc",message="put",remote_zid="c3",remote_cn="executor",disconnected="false"} 3
zenoh_rx_network_message_payload_per_transport_bytes_count{local_id="95fc",message="put",remote_zid="d4",remote_cn="policy",disconnected="true"} 9
zenoh_rx_network_message_payload_per_transport_bytes_count{local_id="95fc",message="put",remote_zid="e5",remote_cn="",disconnected="false"} 1
# EOF"#;

    #[test]
    fn connected_sessions_by_identity_without_those_that_ended() {
        let c = Connected::parse(METRICS);
        assert_eq!(c.sessions(), 4);
        let by = c.identities();
        assert_eq!(by.get("arm"), Some(&1));
        assert_eq!(by.get("executor"), Some(&2));
        assert_eq!(by.get(UNNAMED), Some(&1));
        assert!(!by.contains_key("policy"), "policy disconnected: {by:?}");
        assert_eq!(
            c.summary(),
            "4 sessions: (no certificate name), arm, executor (2)"
        );
        assert_eq!(Connected::parse("").summary(), "no session connected");
        let status = c.status("router");
        let value = |key: &str| {
            status
                .values
                .iter()
                .find(|kv| kv.key == key)
                .map(|kv| kv.value.as_str())
        };
        assert_eq!((status.code.as_str(), value("sessions")), (CODE, Some("4")));
        assert_eq!(value("identity/executor"), Some("2"));
    }
}
