//! Episodes: idle -> one controller in charge (teleop, policy, expert, replay) -> ended -> reset -> idle.
//! Every transition is an `EpisodeEvent` on `<robot>/episode/event`, which is how the daemons learn who may
//! command them (docs/spec/stack.md section 5). Part of the wire contract: the operator station, the evaluation and
//! `replay run` announce episodes the same way.

use std::time::Duration;

use crate::msg::tidybot_msgs::{EpisodeEvent, SimEpisode, SimReset};
use crate::msg::Header;
use crate::{BusError, Node, Publisher, Qos};

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EpisodeState {
    Idle,
    Running { controller: String },
    Ended { success: bool },
}

/// The controller name that accepts no commands.
pub const NOBODY: &str = "none";

/// Whether `event` puts `controller` in charge (a START or HANDOVER naming it: Some(true)) or takes charge
/// away from it (END, RESET, a START or HANDOVER naming anyone else: Some(false)); None for an event that
/// is not a transition.
pub fn puts_in_charge(event: &EpisodeEvent, controller: &str) -> Option<bool> {
    let transition = [
        EpisodeEvent::START,
        EpisodeEvent::HANDOVER,
        EpisodeEvent::END,
        EpisodeEvent::RESET,
    ]
    .contains(&event.kind);
    transition.then(|| event.controller == controller)
}

/// The state machine, free of I/O: each accepted request gives the event to announce.
#[derive(Debug, Clone)]
pub struct EpisodeControl {
    state: EpisodeState,
    /// Index of the current (or next) episode.
    index: u32,
    task: String,
    seed: u64,
}

impl EpisodeControl {
    pub fn new(task: &str, seed: u64) -> Self {
        Self {
            state: EpisodeState::Idle,
            index: 0,
            task: task.to_string(),
            seed,
        }
    }

    pub fn state(&self) -> &EpisodeState {
        &self.state
    }

    pub fn index(&self) -> u32 {
        self.index
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    fn event(&self, kind: u8, controller: &str, success: bool, detail: &str) -> EpisodeEvent {
        EpisodeEvent {
            header: Header::default(),
            kind,
            episode_index: self.index,
            task: self.task.clone(),
            seed: self.seed,
            controller: controller.to_string(),
            success,
            detail: detail.to_string(),
        }
    }

    /// Starts an episode with `controller` in charge (from idle).
    pub fn start(&mut self, controller: &str) -> Result<EpisodeEvent, String> {
        if controller.is_empty() || controller == NOBODY {
            return Err("an episode needs a controller".into());
        }
        match self.state {
            EpisodeState::Idle => {
                self.state = EpisodeState::Running {
                    controller: controller.to_string(),
                };
                Ok(self.event(EpisodeEvent::START, controller, false, ""))
            }
            ref other => Err(format!("cannot start from {other:?}: reset first")),
        }
    }

    /// Hands a running episode to another controller (teleop takes over from the policy, ...).
    pub fn hand_over(&mut self, controller: &str) -> Result<EpisodeEvent, String> {
        match &self.state {
            EpisodeState::Running { .. } if !controller.is_empty() && controller != NOBODY => {
                self.state = EpisodeState::Running {
                    controller: controller.to_string(),
                };
                Ok(self.event(EpisodeEvent::HANDOVER, controller, false, ""))
            }
            EpisodeState::Running { .. } => Err("hand over to whom?".into()),
            other => Err(format!("no episode is running ({other:?})")),
        }
    }

    /// Ends the running episode; nobody is in control afterwards.
    pub fn end(&mut self, success: bool, detail: &str) -> Result<EpisodeEvent, String> {
        match self.state {
            EpisodeState::Running { .. } => {
                self.state = EpisodeState::Ended { success };
                Ok(self.event(EpisodeEvent::END, NOBODY, success, detail))
            }
            ref other => Err(format!("no episode is running ({other:?})")),
        }
    }

    /// Back to idle for the next episode (from ended, or to abandon a running one), with the scene's seed.
    pub fn reset(&mut self, seed: u64) -> EpisodeEvent {
        if self.state != EpisodeState::Idle {
            self.index += 1;
        }
        self.seed = seed;
        self.state = EpisodeState::Idle;
        self.event(EpisodeEvent::RESET, NOBODY, false, "")
    }
}

/// The state machine on the bus: announces every transition, and resets the simulator's scene on reset when
/// one serves `<robot>/sim/reset`.
pub struct EpisodeOperator {
    node: Node,
    control: EpisodeControl,
    events: Publisher<EpisodeEvent>,
}

impl EpisodeOperator {
    pub fn new(node: Node, task: &str, seed: u64) -> Result<Self, BusError> {
        let events = node.publisher(&node.keys().episode_event(), Qos::COMMAND)?;
        Ok(Self {
            node,
            control: EpisodeControl::new(task, seed),
            events,
        })
    }

    pub fn control(&self) -> &EpisodeControl {
        &self.control
    }

    pub fn node(&self) -> &Node {
        &self.node
    }

    fn announce(&self, mut event: EpisodeEvent) -> Result<EpisodeEvent, String> {
        self.events.publish(&mut event).map_err(|e| e.to_string())?;
        Ok(event)
    }

    pub fn start(&mut self, controller: &str) -> Result<EpisodeEvent, String> {
        let event = self.control.start(controller)?;
        self.announce(event)
    }

    pub fn hand_over(&mut self, controller: &str) -> Result<EpisodeEvent, String> {
        let event = self.control.hand_over(controller)?;
        self.announce(event)
    }

    pub fn end(&mut self, success: bool, detail: &str) -> Result<EpisodeEvent, String> {
        let event = self.control.end(success, detail)?;
        self.announce(event)
    }

    /// The simulator's judgement of the episode so far, or None where no simulator answers within
    /// `timeout` (a real robot: nobody judges but the operator).
    pub fn judge(&self, timeout: Duration) -> Result<Option<SimEpisode>, String> {
        let keys = self.node.keys();
        match self
            .node
            .call::<_, SimEpisode>(&keys.sim_judge(), &SimReset::default(), timeout)
        {
            Ok(judged) => Ok(Some(judged)),
            Err(BusError::NoReply { .. }) => Ok(None),
            Err(err) => Err(err.to_string()),
        }
    }

    /// Resets the episode and, if a simulator answers within `timeout`, its scene (`task`, `seed`).
    pub fn reset(
        &mut self,
        seed: u64,
        timeout: Duration,
    ) -> Result<(EpisodeEvent, Option<SimEpisode>), String> {
        let event = self.control.reset(seed);
        let request = SimReset {
            task: event.task.clone(),
            seed,
            ..Default::default()
        };
        let scene =
            match self
                .node
                .call::<_, SimEpisode>(&self.node.keys().sim_reset(), &request, timeout)
            {
                Ok(reply) => Some(reply),
                Err(BusError::NoReply { .. }) => None, // a real robot: nobody resets the world
                Err(err) => return Err(err.to_string()),
            };
        Ok((self.announce(event)?, scene))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_put_their_controller_in_charge_and_take_charge_from_the_rest() {
        let mut c = EpisodeControl::new("lift_cube", 3);
        let start = c.start("policy").unwrap();
        assert_eq!(puts_in_charge(&start, "policy"), Some(true));
        assert_eq!(puts_in_charge(&start, "teleop"), Some(false));
        let end = c.end(true, "").unwrap();
        assert_eq!(puts_in_charge(&end, "policy"), Some(false));
        let unknown = EpisodeEvent { kind: 200, ..start };
        assert_eq!(puts_in_charge(&unknown, "policy"), None);
    }

    #[test]
    fn one_controller_at_a_time_through_an_episode() {
        let mut c = EpisodeControl::new("lift_cube", 3);
        assert!(c.end(true, "").is_err(), "ended an episode that never ran");
        let start = c.start("teleop").unwrap();
        assert_eq!(
            (start.kind, start.controller.as_str()),
            (EpisodeEvent::START, "teleop")
        );
        assert!(c.start("policy").is_err(), "two episodes at once");
        let handover = c.hand_over("policy").unwrap();
        assert_eq!(handover.controller, "policy");
        let end = c.end(true, "cube lifted").unwrap();
        assert_eq!((end.controller.as_str(), end.success), ("none", true));
        assert!(c.start("teleop").is_err(), "started without a reset");
        let reset = c.reset(4);
        assert_eq!(
            (reset.kind, reset.episode_index, reset.seed),
            (EpisodeEvent::RESET, 1, 4)
        );
        assert_eq!(c.start("expert").unwrap().episode_index, 1);
        assert!(c.start("none").is_err());
    }
}
