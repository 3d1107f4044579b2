use bus::liveliness::AliveWatch;
use bus::msg::tidybot_msgs::EpisodeEvent;
use bus::{BusError, Delivery, Node, Subscriber};

/// The one controller whose commands count. It changes only with an episode event (a HANDOVER, START, ...
/// naming the controller in charge); `none` accepts nobody.
pub struct Authority {
    controller: String,
    events: Subscriber<EpisodeEvent>,
    alive: AliveWatch,
    ignored: u64,
}

/// The controller name that accepts no commands.
pub const NOBODY: &str = "none";

impl Authority {
    pub fn new(node: &Node, initial: &str) -> Result<Self, BusError> {
        Ok(Self {
            controller: initial.to_string(),
            events: node.subscriber(&node.keys().episode_event(), Delivery::Fifo(32))?,
            alive: node.watch_alive()?,
            ignored: 0,
        })
    }

    /// Applies pending episode events (the controller they name takes over) and returns them, oldest first,
    /// for the daemon's own reactions (a START resets odometry).
    pub fn poll(&mut self) -> Vec<EpisodeEvent> {
        let events: Vec<EpisodeEvent> = self.events.drain().into_iter().map(|r| r.msg).collect();
        for event in &events {
            if event.controller != self.controller {
                tracing::info!(from = %self.controller, to = %event.controller, "control handed over");
                self.controller.clone_from(&event.controller);
            }
        }
        events
    }

    pub fn controller(&self) -> &str {
        &self.controller
    }

    /// Whether a command from `source` counts; others are counted as ignored.
    pub fn accepts(&mut self, source: &str) -> bool {
        let ok = self.controller != NOBODY && source == self.controller;
        if !ok {
            self.ignored += 1;
        }
        ok
    }

    pub fn ignored(&self) -> u64 {
        self.ignored
    }

    /// Whether the controlling process is alive (its `<robot>/alive/<name>` token is there).
    pub fn controller_alive(&self) -> bool {
        self.controller != NOBODY && self.alive.is_alive(&self.controller)
    }
}
