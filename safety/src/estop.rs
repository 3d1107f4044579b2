use bus::msg::tidybot_msgs::EStop;
use bus::{BusError, Delivery, Node, Subscriber};

/// `<robot>/estop` engages it; once engaged it stays engaged until a message on `<robot>/estop/reset`
/// (with `engaged: false`) resets it. An `engaged: false` on the engage key resets nothing: the router
/// lets anyone engage but only operators reset, and it can only tell them apart by key.
pub struct EStopLatch {
    estop: Subscriber<EStop>,
    reset: Subscriber<EStop>,
    engaged: Option<EStop>,
}

impl EStopLatch {
    pub fn new(node: &Node) -> Result<Self, BusError> {
        Ok(Self {
            estop: node.subscriber(&node.keys().estop(), Delivery::Fifo(32))?,
            reset: node.subscriber(&node.keys().estop_reset(), Delivery::Fifo(32))?,
            engaged: None,
        })
    }

    /// Applies pending e-stop messages; true while engaged. An engage wins over a reset that came in the
    /// same poll (the safe side when the order between two keys is unknown).
    pub fn poll(&mut self) -> bool {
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
        self.engaged.is_some()
    }

    /// The message that engaged it, while engaged.
    pub fn engaged_by(&self) -> Option<&EStop> {
        self.engaged.as_ref()
    }
}
