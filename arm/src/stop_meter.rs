//! How the arm stopped: from the period a stop (e-stop, watchdog, controller loss) was ordered to the first
//! report at rest, the time it took and how far each joint and the tool travelled, on the measured joints.
//! The daemon reports it on its status topic, so a deployment can check its stops against the physics
//! (v^2 / 2a per joint at the joints' acceleration limits) instead of trusting the trajectory generator.

use bus::msg::diagnostic_msgs::KeyValue;
use bus::Time;
use urdf::Pose;

use crate::driver::ArmFeedback;

/// A joint slower than this (rad/s) counts as at rest.
pub const REST_SPEED_RAD_S: f64 = 1e-3;

/// One finished stop.
#[derive(Debug, Clone, PartialEq)]
pub struct StopReport {
    /// Why the arm was stopped: `estop`, `watchdog`, `controller_lost`.
    pub reason: &'static str,
    /// From the first stopping period to the first measured report at rest (s).
    pub time_s: f64,
    /// How far each joint went after the stop was ordered (rad, largest excursion).
    pub joint_travel_rad: [f64; 7],
    /// Each joint's measured speed when the stop was ordered (rad/s).
    pub joint_speed_rad_s: [f64; 7],
    /// Straight-line distance of the tool from where it was when the stop was ordered to where it came to rest (m).
    pub tool_travel_m: f64,
}

impl StopReport {
    /// Status values, machine-readable (`joint_*` lists are comma-separated, joint 1 first).
    pub fn values(&self) -> Vec<KeyValue> {
        let list = |v: &[f64; 7]| {
            v.iter()
                .map(|x| format!("{x:.6}"))
                .collect::<Vec<_>>()
                .join(",")
        };
        let max_travel = self.joint_travel_rad.iter().copied().fold(0.0, f64::max);
        [
            ("reason", self.reason.to_string()),
            ("stop_time_s", format!("{:.6}", self.time_s)),
            ("max_joint_travel_rad", format!("{max_travel:.6}")),
            ("joint_travel_rad", list(&self.joint_travel_rad)),
            ("joint_speed_rad_s", list(&self.joint_speed_rad_s)),
            ("tool_travel_m", format!("{:.6}", self.tool_travel_m)),
        ]
        .into_iter()
        .map(|(key, value)| KeyValue {
            key: key.into(),
            value,
        })
        .collect()
    }
}

struct Stopping {
    reason: &'static str,
    started: Time,
    joints: [f64; 7],
    speed: [f64; 7],
    tool: Pose,
    travel: [f64; 7],
}

enum Phase {
    /// Not being stopped.
    Free,
    /// Stopping, not yet at rest (boxed: a few hundred bytes, once per stop).
    Measuring(Box<Stopping>),
    /// At rest, measured (or stopped from rest: nothing to measure) until the stop is lifted.
    Done,
}

pub struct StopMeter {
    phase: Phase,
}

impl Default for StopMeter {
    fn default() -> Self {
        Self { phase: Phase::Free }
    }
}

impl StopMeter {
    /// One period: `stopping` is why a stop is ordered in this period (the guard orders it while the arm
    /// still has a goal, then holds it without one), `tracking` whether the arm follows a goal again (the
    /// stop is over), `tool` the tool pose at the measured joints. Returns the report in the period the
    /// arm comes to rest.
    pub fn observe(
        &mut self,
        stopping: Option<&'static str>,
        tracking: bool,
        feedback: &ArmFeedback,
        tool: &Pose,
    ) -> Option<StopReport> {
        if tracking {
            self.phase = Phase::Free;
            return None;
        }
        let at_rest = feedback
            .velocities
            .iter()
            .all(|v| v.abs() < REST_SPEED_RAD_S);
        match &mut self.phase {
            Phase::Free => {
                let reason = stopping?;
                self.phase = if at_rest {
                    Phase::Done
                } else {
                    Phase::Measuring(Box::new(Stopping {
                        reason,
                        started: feedback.stamp,
                        joints: feedback.joints,
                        speed: feedback.velocities.map(f64::abs),
                        tool: *tool,
                        travel: [0.0; 7],
                    }))
                };
                None
            }
            Phase::Measuring(s) => {
                for i in 0..7 {
                    s.travel[i] = s.travel[i].max((feedback.joints[i] - s.joints[i]).abs());
                }
                if !at_rest {
                    return None;
                }
                let report = StopReport {
                    reason: s.reason,
                    time_s: feedback.stamp.seconds_since(s.started),
                    joint_travel_rad: s.travel,
                    joint_speed_rad_s: s.speed,
                    tool_travel_m: tool.distance_to(&s.tool),
                };
                self.phase = Phase::Done;
                Some(report)
            }
            Phase::Done => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tool pose at `x` on the x axis.
    fn tool(x: f64) -> Pose {
        Pose {
            position: [x, 0.0, 0.0],
            quaternion: [0.0, 0.0, 0.0, 1.0],
        }
    }

    fn at(t: f64, q0: f64, v0: f64) -> ArmFeedback {
        ArmFeedback {
            stamp: Time::from_secs_f64(t),
            joints: [q0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            velocities: [v0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            gripper: 0.0,
        }
    }

    #[test]
    fn a_braking_joint_is_measured_from_the_order_to_rest() {
        // Joint 1 at 1 rad/s braking at 4 rad/s^2: 0.25 s and 0.125 rad.
        let mut meter = StopMeter::default();
        assert_eq!(
            meter.observe(None, true, &at(0.0, 0.0, 1.0), &tool(0.0)),
            None
        );
        let (dt, a) = (0.01, 4.0);
        let mut report = None;
        for k in 0..=40 {
            let t = k as f64 * dt;
            let v = (1.0 - a * t).max(0.0);
            let q = if v > 0.0 { t - a * t * t / 2.0 } else { 0.125 };
            // Ordered once; the periods after hold without a goal and without a new order.
            let order = (k == 0).then_some("estop");
            report = report.or(meter.observe(order, false, &at(1.0 + t, q, v), &tool(q)));
        }
        let report = report.expect("a report once at rest");
        assert_eq!(report.reason, "estop");
        assert!((report.time_s - 0.25).abs() < 1e-9, "{}", report.time_s);
        assert!((report.joint_travel_rad[0] - 0.125).abs() < 1e-9);
        assert!((report.joint_speed_rad_s[0] - 1.0).abs() < 1e-12);
        assert!((report.tool_travel_m - 0.125).abs() < 1e-9);
        // Still stopped: one report per stop.
        assert_eq!(
            meter.observe(Some("estop"), false, &at(2.0, 0.125, 0.0), &tool(0.0)),
            None
        );
    }

    #[test]
    fn a_stop_ordered_at_rest_or_lifted_before_rest_reports_nothing() {
        let mut meter = StopMeter::default();
        assert_eq!(
            meter.observe(Some("watchdog"), false, &at(0.0, 0.0, 0.0), &tool(0.0)),
            None
        );
        assert_eq!(
            meter.observe(None, false, &at(0.1, 0.0, 0.0), &tool(0.0)),
            None
        );
        let mut meter = StopMeter::default();
        meter.observe(Some("watchdog"), false, &at(0.0, 0.0, 1.0), &tool(0.0));
        meter.observe(None, true, &at(0.01, 0.01, 1.0), &tool(0.0));
        assert_eq!(
            meter.observe(None, false, &at(0.02, 0.02, 0.0), &tool(0.0)),
            None
        );
    }
}
