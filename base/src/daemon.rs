//! The base daemon's loop: one step per driver report (so it runs at the driver's rate and lock-steps with the
//! simulator), with the safety layer deciding whether the base may move.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use bus::liveliness::AliveToken;
use bus::lockstep::DeferredCommands;
use bus::msg::tidybot_msgs::{BaseCommand, BaseState, EpisodeEvent};
use bus::msg::Header;
use bus::{BusError, Delivery, Node, Publisher, Qos, Subscriber};
use safety::{Guard, Stop};

use crate::controller::{BaseConfig, BaseController, Goal};
use crate::driver::{BaseDriver, DriverError};

/// The name the daemon runs under (`<robot>/alive/base`, `<robot>/status/base`).
pub const NODE_NAME: &str = "base";

pub struct BaseDaemon<D: BaseDriver> {
    node: Node,
    driver: D,
    controller: BaseController,
    guard: Guard,
    commands: Subscriber<BaseCommand>,
    deferred: DeferredCommands<BaseCommand>,
    state: Publisher<BaseState>,
    feedback_timeout: Duration,
    _alive: AliveToken,
}

impl<D: BaseDriver> BaseDaemon<D> {
    /// `controller`: who is in control until an episode event says otherwise (`none`: nobody).
    pub fn new(
        node: Node,
        driver: D,
        config: BaseConfig,
        controller: &str,
    ) -> Result<Self, BusError> {
        let keys = node.keys().clone();
        Ok(Self {
            guard: Guard::new(
                &node,
                controller,
                config.command_timeout_s,
                config.lockstep,
                config.estop_file.as_deref(),
            )?,
            // The newest few of each source: a flood from one cannot starve the controller in charge.
            commands: node.subscriber(&keys.base_cmd_any(), Delivery::NewestPerKey(8))?,
            deferred: DeferredCommands::new(config.lockstep),
            state: node.publisher(&keys.base_state(), Qos::state_stream(config.lockstep))?,
            feedback_timeout: Duration::from_millis(200),
            controller: BaseController::new(config),
            _alive: node.declare_alive()?,
            driver,
            node,
        })
    }

    pub fn node(&self) -> &Node {
        &self.node
    }

    pub fn controller(&self) -> &BaseController {
        &self.controller
    }

    /// Runs until `stop` is set.
    pub fn run(&mut self, stop: &AtomicBool) {
        while !stop.load(Ordering::Relaxed) {
            self.step();
        }
    }

    /// Waits for one driver report and answers it. Never fails: problems become status reasons.
    pub fn step(&mut self) {
        let feedback = match self.driver.next_feedback(self.feedback_timeout) {
            Ok(Some(f)) => f,
            Ok(None) => {
                let now = self.node.clock().now();
                self.guard
                    .status()
                    .warn(now, "driver_silent", "no report from the base driver");
                return;
            }
            Err(DriverError::NotFinite) => {
                let now = self.node.clock().now();
                self.guard
                    .status()
                    .warn(now, "driver_not_finite", "the base driver reported NaN");
                return;
            }
            Err(err) => {
                tracing::warn!("base driver: {err}");
                return;
            }
        };
        // The robot's clock is the driver's: commands age and the watchdog runs on report stamps.
        let now = feedback.stamp;
        for event in self.guard.poll_events() {
            if event.kind == EpisodeEvent::START || event.kind == EpisodeEvent::RESET {
                self.controller.reset_odometry();
                self.deferred.clear();
            }
        }
        self.controller.observe(&feedback);
        let due = self.deferred.due(self.commands.drain(), now);
        let commands = &self.commands;
        for received in self
            .guard
            .newest_per_source(now, due, || commands.dropped_per_key())
        {
            let cmd = received.msg;
            if !self
                .guard
                .admit(now, cmd.header.stamp, &received.key, &cmd.source)
            {
                continue;
            }
            match self.controller.check(&cmd) {
                Ok(goal) => {
                    self.controller.set_goal(goal);
                    self.guard.accepted(now);
                }
                Err(rejection) => self.guard.refused(now, rejection.code, &rejection.message),
            }
        }
        let moving = self.controller.goal() != Goal::Hold;
        let stop = self.guard.stop(now, moving).map(|reason| match reason {
            Stop::EStop => BaseState::MODE_ESTOP,
            Stop::ControllerLost | Stop::Watchdog => BaseState::MODE_BRAKING,
        });
        let twist = self.controller.step(stop);
        if let Err(err) = self.driver.command_velocity(twist, feedback.stamp) {
            tracing::warn!("base driver: {err}");
        }
        self.publish_state(now);
    }

    fn publish_state(&mut self, now: bus::Time) {
        let m = self.controller.measured();
        let state = BaseState {
            header: Header::new(now, "odom"),
            pose: m.position,
            velocity: m.velocity,
            target: self.controller.target(),
            command_age_s: self.guard.command_age_s(now).min(1e9),
            mode: self.controller.mode(),
        };
        if let Err(err) = self.state.publish_stamped(&state) {
            tracing::warn!("cannot publish base state: {err}");
        }
    }
}
