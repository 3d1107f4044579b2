//! What the robot's router refused, said where operators look: zenoh's access control drops a message it
//! does not admit and tells no one, so an intruder (or a node given the wrong role) would meet a silent
//! robot. Zenoh's own statistics (its `stats` feature) count those drops per peer, labelled with the common
//! name of the peer's certificate and the kind of message, in the router's admin space
//! (`@/<zid>/router/metrics`, OpenMetrics text). A router that enforces access control reads them there
//! twice a second and reports what changed on `<robot>/status/<node>` (code [`CODE`]). From the same read,
//! where its node is asked to, it reports who is connected (`crate::hub`, code `router_sessions`).
//!
//! The admin space answers only the router's own session: the access control admits no query on `@/**`
//! from any peer.

use std::collections::BTreeMap;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use zenoh::Wait;

use crate::clock::Clock;
use crate::error::BusError;
use crate::hub::Connected;
use crate::msg::diagnostic_msgs::KeyValue;
use crate::msg::tidybot_msgs::Status;
use crate::msg::Header;
use crate::pubsub::{Publisher, Qos};

/// The status code of a router's report of refused messages.
pub const CODE: &str = "acl_refused";

/// The identity a peer without a certificate name is counted under.
pub(crate) const UNNAMED: &str = "(no certificate name)";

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

/// `name{labels} value [timestamp]` -> (name, labels, value); a sample without labels has none.
pub(crate) fn split_sample(line: &str) -> Option<(&str, &str, &str)> {
    let (name, rest) = match line.find('{') {
        Some(open) => {
            let close = line.rfind('}')?;
            (&line[..open], (&line[open + 1..close], &line[close + 1..]))
        }
        None => {
            let (name, rest) = line.split_once(' ')?;
            (name, ("", rest))
        }
    };
    let (labels, rest) = rest;
    let value = rest.split_whitespace().next()?;
    Some((name, labels, value))
}

/// `a="x",b="y \"quoted\""` -> {a: x, b: y "quoted"}.
pub(crate) fn parse_labels(labels: &str) -> BTreeMap<String, String> {
    let mut parsed = BTreeMap::new();
    let mut rest = labels;
    while let Some(eq) = rest.find("=\"") {
        let name = rest[..eq].trim_start_matches(',').trim().to_string();
        let mut value = String::new();
        let mut chars = rest[eq + 2..].char_indices();
        let mut end = None;
        while let Some((i, c)) = chars.next() {
            match c {
                '\\' => {
                    if let Some((_, escaped)) = chars.next() {
                        value.push(if escaped == 'n' { '\n' } else { escaped });
                    }
                }
                '"' => {
                    end = Some(eq + 2 + i + 1);
                    break;
                }
                c => value.push(c),
            }
        }
        parsed.insert(name, value);
        match end {
            Some(end) => rest = &rest[end..],
            None => break,
        }
    }
    parsed
}

/// Asks the router's own admin space for its drop counts (including sessions that have ended).
pub fn read(session: &zenoh::Session) -> Result<Refusals, BusError> {
    Ok(Refusals::parse(&read_metrics(session)?))
}

/// The router's metrics (OpenMetrics text) from its own admin space, per transport, with those of
/// sessions that have ended.
fn read_metrics(session: &zenoh::Session) -> Result<String, BusError> {
    let key = format!("@/{}/router/metrics", session.info().zid().wait());
    let selector = format!(
        "{key}?compression=false;descriptors=false;disconnected=true;per_link=false;per_key=false"
    );
    let replies = session
        .get(selector)
        .timeout(Duration::from_secs(2))
        .wait()
        .map_err(|e| BusError::zenoh("get", &key, e))?;
    let reply = replies.recv().map_err(|_| BusError::NoReply {
        key: key.clone(),
        timeout_ms: 2000,
    })?;
    let sample = reply.into_result().map_err(|e| BusError::Refused {
        key: key.clone(),
        reason: format!("{e:?}"),
    })?;
    let text = sample
        .payload()
        .try_to_string()
        .map_err(|e| BusError::BadReply {
            key: key.clone(),
            reason: e.to_string(),
        })?;
    Ok(text.into_owned())
}

/// A router's reporter: while held, publishes the refusals on `<robot>/status/<node>` whenever their
/// count grew (at most twice a second), and with `connected_every` the connected sessions whenever they
/// change and at least that often.
pub struct RefusalReport {
    /// Dropped to stop the reporter at once (it waits on it between reads).
    stop: Option<mpsc::Sender<()>>,
    thread: Option<JoinHandle<()>>,
}

const POLL: Duration = Duration::from_millis(500);

/// Where and how a router's report goes.
pub struct ReportTo<'a> {
    pub node: &'a str,
    pub status_key: &'a str,
    pub clock: Arc<dyn Clock>,
    pub graph: Option<&'a crate::ros2::presence::GraphNode>,
    /// Report the connected sessions too, at least this often.
    pub connected_every: Option<Duration>,
}

impl RefusalReport {
    pub fn start(session: zenoh::Session, to: ReportTo) -> Result<Self, BusError> {
        let publisher = Publisher::<Status>::declare(
            &session,
            to.status_key,
            Qos::COMMAND,
            to.clock,
            to.graph,
        )?;
        let (stop, stopped) = mpsc::channel();
        let node = to.node.to_string();
        let connected_every = to.connected_every;
        let thread = std::thread::Builder::new()
            .name("acl-refusals".into())
            .spawn(move || {
                let mut report = Report {
                    publisher,
                    node,
                    connected_every,
                    refusals: Refusals::default(),
                    refusals_reported: 0,
                    connected: None,
                };
                report_until(&stopped, &session, &mut report)
            })
            .map_err(|e| BusError::zenoh("spawn", to.status_key, e))?;
        Ok(Self {
            stop: Some(stop),
            thread: Some(thread),
        })
    }
}

/// What the reporter has seen and said.
struct Report {
    publisher: Publisher<Status>,
    node: String,
    connected_every: Option<Duration>,
    /// Every refusal seen so far (sessions that ended keep theirs).
    refusals: Refusals,
    refusals_reported: u64,
    /// The connected sessions last reported, and when.
    connected: Option<(Connected, Instant)>,
}

impl Report {
    fn take_in(&mut self, metrics: &str) {
        self.refusals.merge(&Refusals::parse(metrics));
        if self.refusals.total() > self.refusals_reported {
            self.refusals_reported = self.refusals.total();
            self.publish(status_of(&self.refusals, &self.node));
        }
        let Some(every) = self.connected_every else {
            return;
        };
        let now = Connected::parse(metrics);
        let last = self.connected.as_ref();
        let changed = last.is_none_or(|(reported, _)| *reported != now);
        if changed {
            tracing::info!("{}", now.summary());
        }
        if changed || last.is_some_and(|(_, at)| at.elapsed() >= every) {
            self.publish(now.status(&self.node));
            self.connected = Some((now, Instant::now()));
        }
    }

    fn publish(&self, mut status: Status) {
        if let Err(err) = self.publisher.publish(&mut status) {
            tracing::warn!("cannot publish the router's {}: {err}", status.code);
        }
    }
}

fn report_until(stopped: &mpsc::Receiver<()>, session: &zenoh::Session, report: &mut Report) {
    let mut failing = false;
    loop {
        // One read for both reports, with the sessions that ended (their refusals still count).
        match read_metrics(session) {
            Ok(metrics) => {
                failing = false;
                report.take_in(&metrics);
            }
            // Said once per failure spell: the router goes on routing whether or not it can count.
            Err(err) if !failing => {
                failing = true;
                tracing::warn!("cannot read the router's metrics: {err}");
            }
            Err(_) => {}
        }
        match stopped.recv_timeout(POLL) {
            Err(RecvTimeoutError::Timeout) => continue,
            Ok(()) | Err(RecvTimeoutError::Disconnected) => return,
        }
    }
}

/// The status message: `count` (the total), then one value per identity and kind of message.
fn status_of(refusals: &Refusals, node: &str) -> Status {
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

impl Drop for RefusalReport {
    fn drop(&mut self) {
        self.stop.take();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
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
    fn counts_never_go_down_when_a_session_ends() {
        let mut seen = Refusals::parse(METRICS);
        seen.merge(&Refusals::parse(
            r#"zenoh_rx_network_message_dropped_payload_per_transport_bytes_count{message="put",reason="access-control",remote_zid="b2",remote_cn="executor"} 5"#,
        ));
        assert_eq!(seen.of("viewer"), 57);
        assert_eq!(seen.of("executor"), 5);
    }

    #[test]
    fn quoted_labels_and_garbage_lines_are_read_safely() {
        let labels = parse_labels(r#"a="x",b="y \"q\" , z",c="""#);
        assert_eq!(labels["a"], "x");
        assert_eq!(labels["b"], r#"y "q" , z"#);
        assert_eq!(labels["c"], "");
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
}
