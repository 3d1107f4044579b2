//! Following the simulator's clock: a node whose stamps must be on simulated time reads the newest tick of
//! `<robot>/sim/clock` (published by `sim serve --clock sim`).

use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::clock::Clock;
use crate::error::BusError;
use crate::msg::tidybot_msgs::SimTick;
use crate::node::Node;
use crate::pubsub::{Delivery, Subscriber};
use crate::time::Time;

/// The simulated time as last published; zero until the first tick arrives.
pub struct SimClock {
    ticks: Mutex<Subscriber<SimTick>>,
    nanos: AtomicI64,
}

impl SimClock {
    /// Follows the clock of `node`'s robot: `let node = node.with_clock(SimClock::follow(&node)?);`.
    pub fn follow(node: &Node) -> Result<Arc<Self>, BusError> {
        let key = node.keys().sim_clock();
        Ok(Arc::new(Self {
            ticks: Mutex::new(node.subscriber(&key, Delivery::Latest(1))?),
            nanos: AtomicI64::new(0),
        }))
    }

    /// Waits (wall time, at most `timeout`) until the simulated time reaches `t`.
    pub fn wait_until(&self, t: Time, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if self.now() >= t {
                return true;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            let next = self
                .ticks
                .lock()
                .ok()
                .and_then(|ticks| ticks.recv_timeout(left.min(Duration::from_millis(10))));
            if let Some(tick) = next {
                self.nanos
                    .fetch_max(tick.msg.header.stamp.as_nanos(), Ordering::AcqRel);
            }
        }
    }
}

impl Clock for SimClock {
    fn now(&self) -> Time {
        // A poisoned lock only means another thread panicked mid-read; the stored time is still valid.
        if let Ok(ticks) = self.ticks.lock() {
            if let Some(tick) = ticks.latest() {
                // Never backwards, even if ticks arrive out of order.
                self.nanos
                    .fetch_max(tick.msg.header.stamp.as_nanos(), Ordering::AcqRel);
            }
        }
        Time::from_nanos(self.nanos.load(Ordering::Acquire))
    }
}
