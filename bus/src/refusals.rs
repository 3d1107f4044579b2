//! What the robot's router refused, said where operators look: zenoh's access control drops a message it
//! does not admit and tells no one, so an intruder (or a node given the wrong role) would meet a silent
//! robot. Zenoh's own statistics (its `stats` feature) count those drops per peer, labelled with the common
//! name of the peer's certificate and the kind of message, in the router's admin space
//! (`@/<zid>/router/metrics`, OpenMetrics text). A router that enforces access control reads them there
//! twice a second and reports what changed on `<robot>/status/<node>` (code [`CODE`]; the reporting thread
//! is `crate::router_report`, which from the same read also says who is connected, `crate::hub`).
//!
//! The admin space answers only the router's own session: the access control admits no query on `@/**`
//! from any peer.

use std::collections::BTreeMap;

use crate::error::BusError;
use crate::metrics::{parse_labels, read_metrics, split_sample, UNNAMED};
use crate::msg::diagnostic_msgs::KeyValue;
use crate::msg::tidybot_msgs::Status;
use crate::msg::Header;

/// The status code of a router's report of refused messages.
pub const CODE: &str = "acl_refused";

/// Messages the access control refused: per peer session (its zid), the identity it authenticated as and
/// the kind of message (`put`, `query`, ...), how many.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Refusals {
    counts: BTreeMap<(String, String, String), u64>,
}

impl Refusals {
    /// Reads zenoh's OpenMetrics text: the `zenoh_{rx,tx}_network_message_dropped_payload_per_transport_bytes_count`
    /// series whose `reason` is `access-control` (a histogram of the dropped payloads' sizes: its count is
    /// the number of messages).
    pub fn parse(metrics: &str) -> Self {
        let mut refusals = Self::default();
        for line in metrics.lines().filter(|l| !l.starts_with('#')) {
            let Some((name, labels, value)) = split_sample(line) else {
                continue;
            };
            if !(name.contains("network_message_dropped_payload_per_transport")
                && name.ends_with("_count"))
            {
                continue;
            }
            let labels = parse_labels(labels);
            let label = |k: &str| labels.get(k).map(String::as_str);
            // Per peer session only: the series without a `remote_zid` are the router's totals of them.
            if label("reason") != Some("access-control") || label("remote_zid").is_none() {
                continue;
            }
            let Ok(count) = value.parse::<f64>() else {
                continue;
            };
            if count <= 0.0 || !count.is_finite() {
                continue;
            }
            let key = (
                label("remote_zid").unwrap_or_default().to_string(),
                label("remote_cn").unwrap_or(UNNAMED).to_string(),
                label("message").unwrap_or("message").to_string(),
            );
            *refusals.counts.entry(key).or_default() += count as u64;
        }
        refusals
    }

    /// Keeps, for each series, the larger count of `self` and `newer`: a session's counts survive its end
    /// even where zenoh forgets a closed transport.
    pub fn merge(&mut self, newer: &Refusals) {
        for (key, &count) in &newer.counts {
            let kept = self.counts.entry(key.clone()).or_default();
            *kept = (*kept).max(count);
        }
    }

    pub fn total(&self) -> u64 {
        self.counts.values().sum()
    }

    /// Refused messages per authenticated identity and kind of message, over all its sessions.
    pub fn by_identity(&self) -> BTreeMap<(String, String), u64> {
        let mut by = BTreeMap::new();
        for ((_, identity, message), count) in &self.counts {
            *by.entry((identity.clone(), message.clone())).or_default() += count;
        }
        by
    }

    /// How many messages of `identity` were refused.
    pub fn of(&self, identity: &str) -> u64 {
        self.counts
            .iter()
            .filter(|((_, who, _), _)| who == identity)
            .map(|(_, n)| n)
            .sum()
    }

    /// For people: `refused 57 messages: viewer 55 put, 2 query; executor 3 put`.
    pub fn summary(&self) -> String {
        let mut per_identity: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for ((identity, message), count) in self.by_identity() {
            per_identity
                .entry(identity)
                .or_default()
                .push(format!("{count} {message}"));
        }
        let parts: Vec<String> = per_identity
            .into_iter()
            .map(|(identity, kinds)| format!("{identity} {}", kinds.join(", ")))
            .collect();
        format!(
            "the router's access control refused {} messages: {}",
            self.total(),
            parts.join("; ")
        )
    }
}

/// Asks the router's own admin space for its drop counts (including sessions that have ended).
pub fn read(session: &zenoh::Session) -> Result<Refusals, BusError> {
    Ok(Refusals::parse(&read_metrics(session)?))
}

/// The status message: `count` (the total), then one value per identity and kind of message.
pub(crate) fn status_of(refusals: &Refusals, node: &str) -> Status {
    let mut values = vec![KeyValue {
        key: "count".into(),
        value: refusals.total().to_string(),
    }];
    values.extend(
        refusals
            .by_identity()
            .into_iter()
            .map(|((identity, message), n)| KeyValue {
                key: format!("{identity}/{message}"),
                value: n.to_string(),
            }),
    );
    Status {
        header: Header::default(),
        level: Status::WARN,
        node: node.to_string(),
        code: CODE.to_string(),
        message: refusals.summary(),
        values,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// As zenoh 1.10.2 writes them (labels shortened): the router's total, then per peer session.
    const METRICS: &str = r#"# TYPE zenoh_rx_network_message_dropped_payload_bytes histogram
zenoh_rx_network_message_dropped_payload_bytes_count{local_id="95fc",local_whatami="router",priority="interactive-high",message="put",protocol="",reason="access-control"} 60
zenoh_rx_network_message_dropped_payload_per_transport_bytes_sum{local_id="95fc",priority="interactive-high",message="put",protocol="",reason="access-control",remote_zid="a1",remote_whatami="client",remote_group="",remote_cn="viewer",disconnected="false"} 1548.0
zenoh_rx_network_message_dropped_payload_per_transport_bytes_count{local_id="95fc",priority="interactive-high",message="put",protocol="",reason="access-control",remote_zid="a1",remote_whatami="client",remote_group="",remote_cn="viewer",disconnected="false"} 50
zenoh_rx_network_message_dropped_payload_per_transport_bytes_count{local_id="95fc",priority="data",message="put",protocol="",reason="access-control",remote_zid="a1",remote_whatami="client",remote_group="",remote_cn="viewer",disconnected="false"} 5
zenoh_rx_network_message_dropped_payload_per_transport_bytes_bucket{local_id="95fc",le="1024.0",priority="data",message="put",protocol="",reason="access-control",remote_zid="a1",remote_cn="viewer",disconnected="false"} 5
zenoh_rx_network_message_dropped_payload_per_transport_bytes_count{local_id="95fc",priority="data",message="query",protocol="",reason="access-control",remote_zid="a1",remote_cn="viewer",disconnected="false"} 2
zenoh_rx_network_message_dropped_payload_per_transport_bytes_count{local_id="95fc",priority="data",message="put",protocol="",reason="access-control",remote_zid="b2",remote_cn="executor",disconnected="true"} 3
zenoh_tx_network_message_dropped_payload_per_transport_bytes_count{local_id="95fc",priority="data",message="put",protocol="tls",reason="congestion",remote_zid="b2",remote_cn="executor",disconnected="false"} 9
zenoh_rx_network_message_payload_per_transport_bytes_count{local_id="95fc",priority="data",message="put",remote_zid="b2",remote_cn="executor",disconnected="false"} 100
# EOF"#;

    #[test]
    fn only_access_control_drops_count_per_identity_and_kind() {
        let r = Refusals::parse(METRICS);
        assert_eq!(r.total(), 60);
        assert_eq!(r.of("viewer"), 57);
        assert_eq!(r.of("executor"), 3);
        assert_eq!(
            r.summary(),
            "the router's access control refused 60 messages: executor 3 put; viewer 55 put, 2 query"
        );
        let status = status_of(&r, "sim");
        assert_eq!(status.code, CODE);
        assert_eq!(status.values[0].value, "60");
        assert!(status
            .values
            .iter()
            .any(|v| v.key == "viewer/query" && v.value == "2"));
    }

    #[test]
    fn garbage_lines_count_nothing() {
        for garbage in [
            "",
            "{",
            "x{a=\"1\"",
            "name{} notanumber",
            "name{a=\"unterminated} 3",
        ] {
            assert_eq!(Refusals::parse(garbage).total(), 0, "{garbage}");
        }
    }

    #[test]
    fn counts_never_go_down_when_a_session_ends() {
        let mut seen = Refusals::parse(METRICS);
        seen.merge(&Refusals::parse(
            r#"zenoh_rx_network_message_dropped_payload_per_transport_bytes_count{message="put",reason="access-control",remote_zid="b2",remote_cn="executor"} 5"#,
        ));
        assert_eq!(seen.of("viewer"), 57);
        assert_eq!(seen.of("executor"), 5);
    }
}
