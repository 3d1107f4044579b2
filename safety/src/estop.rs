use bus::msg::tidybot_msgs::EStop;
use bus::{BusError, Delivery, Node, Subscriber};

/// `<robot>/estop`: once engaged, stays engaged until a message with `engaged: false` resets it.
pub struct EStopLatch {
    estop: Subscriber<EStop>,
    engaged: Option<EStop>,
}

impl EStopLatch {
    pub fn new(node: &Node) -> Result<Self, BusError> {
        Ok(Self {
            estop: node.subscriber(&node.keys().estop(), Delivery::Fifo(32))?,
            engaged: None,
        })
    }

    /// Applies pending e-stop messages in order; true while engaged.
    pub fn poll(&mut self) -> bool {
        for m in self.estop.drain() {
            if m.msg.engaged {
                if self.engaged.is_none() {
                    tracing::warn!(source = %m.msg.source, reason = %m.msg.reason, "e-stop engaged");
                }
                self.engaged = Some(m.msg);
            } else if let Some(was) = self.engaged.take() {
                tracing::info!(source = %m.msg.source, engaged_by = %was.source, "e-stop reset");
            }
        }
        self.engaged.is_some()
    }

    /// The message that engaged it, while engaged.
    pub fn engaged_by(&self) -> Option<&EStop> {
        self.engaged.as_ref()
    }
}
