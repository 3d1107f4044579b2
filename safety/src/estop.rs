use std::time::Duration;

use bus::msg::tidybot_msgs::EStop;
use bus::service::Service;
use bus::{BusError, Delivery, Node, Publisher, Qos, Subscriber};

use crate::estop_record::{EStopRecord, RecordWriter};

/// How long a node that starts waits for the other holders to say whether the e-stop is engaged.
pub const ASK_PEERS: Duration = Duration::from_millis(400);

/// `<robot>/estop` engages it; once engaged it stays engaged until a message on `<robot>/estop/reset`
/// (with `engaged: false`) resets it. An `engaged: false` on the engage key resets nothing: the router
/// lets anyone engage but only operators reset, and it can only tell them apart by key.
///
/// The latch outlives a restart: every holder (both daemons, the operator station) answers on
/// `<robot>/estop/state/<node>` whether it holds the e-stop engaged, and a holder that starts asks them all
/// first and comes up engaged where any of them is (a daemon killed and restarted while the e-stop is
/// engaged stays stopped until an operator resets it). With a record on disk ([`EStopRecord`]) it also
/// outlives a restart of every holder at once: the record is read at start and written at every change.
pub struct EStopLatch {
    estop: Subscriber<EStop>,
    reset: Subscriber<EStop>,
    state: Service<EStop, EStop>,
    engaged: Option<EStop>,
    record: Option<RecordWriter>,
}

impl EStopLatch {
    /// `record`: where the latch is also kept on disk (None: in the holders' memory only).
    pub fn new(node: &Node, record: Option<EStopRecord>) -> Result<Self, BusError> {
        let keys = node.keys();
        // Anyone may publish on the engage key, so a flood there (of resets, which it ignores) must never
        // push out or crowd out a real engage: the newest few of each kind are kept apart.
        let estop =
            node.subscriber_classed::<EStop>(&keys.estop(), Delivery::NewestPerKey(4), |r| {
                if r.msg.engaged {
                    "engage"
                } else {
                    "not an engage"
                }
            })?;
        let reset = node.subscriber(&keys.estop_reset(), Delivery::Latest(4))?;
        // Asked before this node answers itself: only the others know what happened before it started.
        let engaged = engaged_elsewhere(node)?.or_else(|| record.as_ref()?.load());
        if let Some(e) = &engaged {
            tracing::warn!(
                source = %e.source,
                reason = %e.reason,
                "the e-stop was engaged before this start: stopped until an operator resets it"
            );
        }
        let latch = Self {
            estop,
            reset,
            state: node.service(&keys.estop_state(node.name())?)?,
            engaged,
            record: record.map(RecordWriter::spawn),
        };
        latch.write_record();
        Ok(latch)
    }

    /// Keeps the record (if any) in step with the latch, in the background (see [`RecordWriter`]). A
    /// record that cannot be written is reported; the latch in memory still holds.
    fn write_record(&self) {
        if let Some(record) = &self.record {
            record.write(self.engaged.as_ref());
        }
    }

    /// Applies pending e-stop messages and answers who asks; true while engaged. An engage wins over a reset
    /// that came in the same poll (the safe side when the order between two keys is unknown).
    pub fn poll(&mut self) -> bool {
        let was_engaged = self.engaged.is_some();
        let resets: Vec<EStop> = self
            .reset
            .drain()
            .into_iter()
            .map(|m| m.msg)
            .filter(|m| !m.engaged)
            .collect();
        if let (Some(was), Some(reset)) = (&self.engaged, resets.last()) {
            tracing::info!(source = %reset.source, engaged_by = %was.source, "e-stop reset");
            self.engaged = None;
        }
        for m in self.estop.drain() {
            if m.msg.engaged {
                if self.engaged.is_none() {
                    tracing::warn!(source = %m.msg.source, reason = %m.msg.reason, "e-stop engaged");
                }
                self.engaged = Some(m.msg);
            } else if self.engaged.is_some() {
                tracing::warn!(source = %m.msg.source, "e-stop reset on the engage key ignored: reset on estop/reset");
            }
        }
        if self.engaged.is_some() != was_engaged {
            self.write_record();
        }
        self.answer();
        self.engaged.is_some()
    }

    /// The message that engaged it, while engaged.
    pub fn engaged_by(&self) -> Option<&EStop> {
        self.engaged.as_ref()
    }

    fn answer(&self) {
        while let Some(request) = self.state.try_next() {
            let state = self.engaged.clone().unwrap_or_default();
            if let Err(e) = request.reply(&state) {
                tracing::warn!("cannot answer the e-stop state: {e}");
            }
        }
    }
}

/// The e-stop's two buttons as a node presses them: engage on `<robot>/estop` (anyone may), reset on
/// `<robot>/estop/reset` (the router lets operators alone publish there).
pub struct EStopSwitch {
    engage: Publisher<EStop>,
    reset: Publisher<EStop>,
}

impl EStopSwitch {
    pub fn new(node: &Node) -> Result<Self, BusError> {
        let keys = node.keys();
        Ok(Self {
            engage: node.publisher(&keys.estop(), Qos::ESTOP)?,
            reset: node.publisher(&keys.estop_reset(), Qos::ESTOP)?,
        })
    }

    /// Engages the e-stop (`engage`) or resets it, as `source`, saying why.
    pub fn press(&self, engage: bool, source: &str, reason: &str) -> Result<(), BusError> {
        let mut message = EStop {
            engaged: engage,
            source: source.to_string(),
            reason: reason.to_string(),
            ..Default::default()
        };
        let publisher = if engage { &self.engage } else { &self.reset };
        publisher.publish(&mut message).map(drop)
    }
}

/// What the e-stop's holders say, by node: every answer on `<robot>/estop/state/*` within [`ASK_PEERS`].
pub fn holders(node: &Node) -> Result<Vec<(String, EStop)>, BusError> {
    let answers = node.call_all::<EStop, EStop>(
        &node.keys().estop_state_any(),
        &EStop::default(),
        ASK_PEERS,
    )?;
    Ok(answers
        .into_iter()
        .filter_map(|(key, state)| {
            let holder = key.rsplit('/').next()?.to_string();
            Some((holder, state.ok()?))
        })
        .collect())
}

/// The first holder's engaging message where any holds the e-stop engaged.
fn engaged_elsewhere(node: &Node) -> Result<Option<EStop>, BusError> {
    Ok(holders(node)?
        .into_iter()
        .map(|(_, state)| state)
        .find(|s| s.engaged))
}
