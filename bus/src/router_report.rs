//! A router's report on its status, `<robot>/status/<node>`: what its access control refused
//! (`crate::refusals`) whenever that grew, and, where its node asks (`Node::report_connected`), who is
//! connected (`crate::hub`) whenever that changes and at least every so often. Both from one read of the
//! router's metrics (`crate::metrics`) twice a second, on a thread of its own that stops when dropped.

use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::clock::Clock;
use crate::error::BusError;
use crate::hub::Connected;
use crate::metrics::read_metrics;
use crate::msg::tidybot_msgs::Status;
use crate::pubsub::{Publisher, Qos};
use crate::refusals::{status_of, Refusals};

/// A router's reporter: while held, publishes the refusals on `<robot>/status/<node>` whenever their
/// count grew (at most twice a second), and with `connected_every` the connected sessions whenever they
/// change and at least that often.
pub struct RouterReport {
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

impl RouterReport {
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
            .name("router-report".into())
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

impl Drop for RouterReport {
    fn drop(&mut self) {
        self.stop.take();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
