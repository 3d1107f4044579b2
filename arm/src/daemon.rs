//! The arm daemon's loop: one step per driver report, the safety layer deciding whether the arm may move.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use bus::liveliness::AliveToken;
use bus::lockstep::DeferredCommands;
use bus::msg::geometry_msgs::Pose as PoseMsg;
use bus::msg::tidybot_msgs::{ArmCommand, ArmState, EpisodeEvent, Status};
use bus::msg::Header;
use bus::{BusError, Delivery, Node, Publisher, Qos, Subscriber, Time};
use safety::{Guard, Stop};

use crate::controller::{ArmConfig, ArmController};
use crate::driver::{ArmDriver, ArmFeedback, DriverError};
use crate::stop_meter::StopMeter;

/// The name the daemon runs under (`<robot>/alive/arm`, `<robot>/status/arm`).
pub const NODE_NAME: &str = "arm";

pub struct ArmDaemon<D: ArmDriver> {
    node: Node,
    driver: D,
    controller: ArmController,
    guard: Guard,
    commands: Subscriber<ArmCommand>,
    deferred: DeferredCommands<ArmCommand>,
    state: Publisher<ArmState>,
    stop_meter: StopMeter,
    _alive: AliveToken,
}

impl<D: ArmDriver> ArmDaemon<D> {
    /// `controller`: who is in control until an episode event says otherwise (`none`: nobody).
    pub fn new(
        node: Node,
        driver: D,
        config: ArmConfig,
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
            commands: node.subscriber(&keys.arm_cmd_any(), Delivery::NewestPerKey(8))?,
            deferred: DeferredCommands::new(config.lockstep),
            state: node.publisher(&keys.arm_state(), Qos::state_stream(config.lockstep))?,
            controller: ArmController::new(config),
            stop_meter: StopMeter::default(),
            _alive: node.declare_alive()?,
            driver,
            node,
        })
    }

    pub fn run(&mut self, stop: &AtomicBool) {
        while !stop.load(Ordering::Relaxed) {
            self.step();
        }
    }

    fn driver_report(&mut self) -> Option<ArmFeedback> {
        let (code, message) = match self.driver.next_feedback(Duration::from_millis(200)) {
            Ok(Some(f)) => return Some(f),
            Ok(None) => ("driver_silent", "no report from the arm driver".to_string()),
            Err(DriverError::NotFinite) => (
                "driver_not_finite",
                "the arm driver reported NaN".to_string(),
            ),
            Err(err @ DriverError::Report(_)) => ("driver_report", err.to_string()),
            Err(err) => {
                tracing::warn!("arm driver: {err}");
                return None;
            }
        };
        let now = self.node.clock().now();
        self.guard.status().warn(now, code, &message);
        None
    }

    /// Waits for one driver report and answers it. Never fails: problems become status reasons.
    pub fn step(&mut self) {
        let Some(feedback) = self.driver_report() else {
            return;
        };
        let now = feedback.stamp;
        for event in self.guard.poll_events() {
            if event.kind == EpisodeEvent::START || event.kind == EpisodeEvent::RESET {
                // The scene may have been reset under the arm (the simulator teleports it home).
                self.controller.reset();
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
                Ok((goal, remark)) => {
                    self.controller.set_goal(goal);
                    self.guard.accepted(now);
                    if let Some(r) = remark {
                        self.guard.refused(now, r.code, &r.message);
                    }
                }
                Err(refusal) => self.guard.refused(now, refusal.code, &refusal.message),
            }
        }
        let moving = self.controller.goal().is_some();
        let reason = self.guard.stop(now, moving);
        self.report_stop(reason, moving && reason.is_none(), &feedback);
        let stop = reason.map(|reason| match reason {
            Stop::EStop => ArmState::MODE_ESTOP,
            Stop::ControllerLost | Stop::Watchdog => ArmState::MODE_HOLDING,
        });
        let (joints, gripper) = self.controller.step(stop);
        if let Err(err) = self.driver.command(joints, gripper, feedback.stamp) {
            tracing::warn!("arm driver: {err}");
        }
        self.publish_state(now, &feedback);
    }

    /// Measures a stop on the reports the driver gives and, once the arm is at rest, says on status how long
    /// it took and how far it went.
    fn report_stop(&mut self, reason: Option<Stop>, tracking: bool, feedback: &ArmFeedback) {
        let Some(tool) = self.controller.measured_tool() else {
            return;
        };
        let reason = reason.map(Stop::code);
        if let Some(report) = self.stop_meter.observe(reason, tracking, feedback, &tool) {
            let message = format!(
                "stopped ({}) in {:.3} s, tool {:.1} mm",
                report.reason,
                report.time_s,
                report.tool_travel_m * 1e3
            );
            self.guard.status().report_values(
                feedback.stamp,
                Status::OK,
                "arm_stopped",
                &message,
                report.values(),
            );
        }
    }

    fn publish_state(&mut self, now: Time, feedback: &ArmFeedback) {
        let tool = self.controller.measured_tool().unwrap_or(urdf::Pose {
            position: [0.0; 3],
            quaternion: [0.0, 0.0, 0.0, 1.0],
        });
        let state = ArmState {
            header: Header::new(now, "base_link"),
            position: feedback.joints,
            velocity: feedback.velocities,
            tool_pose: PoseMsg::new(tool.position, tool.quaternion),
            gripper: feedback.gripper,
            command_age_s: self.guard.command_age_s(now).min(1e9),
            mode: self.controller.mode(),
        };
        if let Err(err) = self.state.publish_stamped(&state) {
            tracing::warn!("cannot publish arm state: {err}");
        }
    }
}
