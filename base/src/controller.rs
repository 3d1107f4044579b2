//! The base controller without I/O: checks commands, keeps the episode's odometry frame, drives to a pose
//! target on the braking curve from the measured pose (`motion::approach_twist`, the law the simulator's
//! in-process stand-in records demonstrations with), runs the trajectory generator for velocity commands and
//! stops, and turns the result into a body-frame twist.

use bus::msg::tidybot_msgs::{BaseCommand, BaseState};
use motion::{approach_twist, wrap_angle, Limits, MotionState, Otg, Progress};

use crate::driver::BaseFeedback;

#[derive(Debug, Clone, PartialEq)]
pub struct BaseConfig {
    pub limits: Limits<3>,
    /// Control period (s): one step per driver report.
    pub dt: f64,
    /// Pose targets must lie within this distance of the odometry origin (m).
    pub workspace_radius_m: f64,
    /// A pose target farther than this from where the base is now is refused (m): a typo or a corrupt
    /// command, not a plan.
    pub max_step_m: f64,
    pub command_timeout_s: f64,
    /// Lock-stepped with the simulator: a command takes effect at the first driver report stamped after it
    /// (`bus::lockstep::DeferredCommands`).
    pub lockstep: bool,
    /// Where the e-stop latch is also kept on disk (`--estop-file`), so it outlives a restart of every
    /// process at once.
    pub estop_file: Option<std::path::PathBuf>,
}

impl Default for BaseConfig {
    fn default() -> Self {
        Self {
            limits: Limits {
                velocity: [0.5, 0.5, 1.57],
                acceleration: [0.5, 0.5, 1.57],
            },
            dt: 0.01,
            workspace_radius_m: 5.0,
            max_step_m: 3.0,
            command_timeout_s: safety::COMMAND_TIMEOUT_S,
            lockstep: false,
            estop_file: None,
        }
    }
}

/// Why a command was refused: a machine-readable code and a sentence.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejection {
    pub code: &'static str,
    pub message: String,
}

fn reject(code: &'static str, message: impl Into<String>) -> Rejection {
    Rejection {
        code,
        message: message.into(),
    }
}

/// How far (m/s, m/s, rad/s, in the base frame) the twist commanded last may lead the measured one before the
/// plan starts again from the measurement: several times what a base lagging by 0.1 s at full acceleration
/// leads by.
pub const PLAN_SLACK: [f64; 3] = [0.15, 0.15, 0.5];

/// What the base is asked to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Goal {
    Hold,
    /// x, y, theta in odom (theta unwrapped near the current heading).
    Pose([f64; 3]),
    /// vx, vy, omega in the base frame.
    Velocity([f64; 3]),
}

pub struct BaseController {
    config: BaseConfig,
    otg: Otg<3>,
    goal: Goal,
    /// The driver pose that is the odometry origin of this episode.
    origin: Option<[f64; 3]>,
    /// The newest measured pose and velocity in odom.
    measured: MotionState<3>,
    /// Whether the trajectory starts from a measured state yet.
    anchored: bool,
    /// The body twist commanded last period: where the next toward a pose starts (`approach`).
    last_twist: [f64; 3],
    mode: u8,
}

impl BaseController {
    pub fn new(config: BaseConfig) -> Self {
        Self {
            otg: Otg::new(config.limits, config.dt, [0.0; 3]),
            config,
            goal: Goal::Hold,
            origin: None,
            measured: MotionState::at_rest([0.0; 3]),
            anchored: false,
            last_twist: [0.0; 3],
            mode: BaseState::MODE_IDLE,
        }
    }

    pub fn config(&self) -> &BaseConfig {
        &self.config
    }

    pub fn goal(&self) -> Goal {
        self.goal
    }

    /// Pose and velocity in the episode's odometry frame.
    pub fn measured(&self) -> &MotionState<3> {
        &self.measured
    }

    pub fn mode(&self) -> u8 {
        self.mode
    }

    /// Makes the current pose the odometry origin (episode start).
    pub fn reset_odometry(&mut self) {
        self.origin = None;
        self.anchored = false;
        self.goal = Goal::Hold;
    }

    /// Takes a driver report into the odometry frame.
    pub fn observe(&mut self, feedback: &BaseFeedback) {
        let origin = *self.origin.get_or_insert(feedback.pose);
        let (s, c) = origin[2].sin_cos();
        let (dx, dy) = (feedback.pose[0] - origin[0], feedback.pose[1] - origin[1]);
        let [vx, vy, w] = feedback.velocity;
        self.measured = MotionState {
            position: [
                c * dx + s * dy,
                -s * dx + c * dy,
                feedback.pose[2] - origin[2],
            ],
            velocity: [c * vx + s * vy, -s * vx + c * vy, w],
            acceleration: [0.0; 3],
        };
        if !self.anchored {
            self.otg.reset(self.measured);
            self.anchored = true;
        }
    }

    /// Checks a command against the limits; the goal it stands for, or why not.
    pub fn check(&self, cmd: &BaseCommand) -> Result<Goal, Rejection> {
        if !cmd.target.iter().all(|v| v.is_finite()) {
            return Err(reject(
                "non_finite",
                "base command with a NaN or infinite value",
            ));
        }
        match cmd.mode {
            BaseCommand::MODE_POSE => {
                let [x, y, theta] = cmd.target;
                let here = self.measured.position;
                if x.hypot(y) > self.config.workspace_radius_m {
                    return Err(reject(
                        "outside_workspace",
                        format!(
                            "target ({x:.2}, {y:.2}) is more than {} m from the odometry origin",
                            self.config.workspace_radius_m
                        ),
                    ));
                }
                let step = (x - here[0]).hypot(y - here[1]);
                if step > self.config.max_step_m {
                    return Err(reject(
                        "step_too_large",
                        format!(
                            "target is {step:.2} m away (at most {} m)",
                            self.config.max_step_m
                        ),
                    ));
                }
                // Turn the short way: the heading target nearest the current (unwrapped) heading.
                Ok(Goal::Pose([x, y, here[2] + wrap_angle(theta - here[2])]))
            }
            BaseCommand::MODE_VELOCITY => {
                let l = &self.config.limits.velocity;
                Ok(Goal::Velocity(std::array::from_fn(|i| {
                    cmd.target[i].clamp(-l[i], l[i])
                })))
            }
            other => Err(reject(
                "bad_mode",
                format!("unknown base command mode {other}"),
            )),
        }
    }

    pub fn set_goal(&mut self, goal: Goal) {
        self.goal = goal;
    }

    /// One control period. `stop` names why the base must brake (e-stop, watchdog, controller gone), if it
    /// must. Returns the body-frame twist for the driver.
    pub fn step(&mut self, stop: Option<u8>) -> [f64; 3] {
        let twist = self.plan(stop);
        self.last_twist = twist;
        twist
    }

    fn plan(&mut self, stop: Option<u8>) -> [f64; 3] {
        // Re-anchor the trajectory on the measured state when they part (pushed, blocked, after an e-stop).
        let drift = (0..2)
            .map(|i| (self.otg.state().position[i] - self.measured.position[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        if drift > 0.10 {
            self.otg.reset(self.measured);
        }
        let result = match (stop, self.goal) {
            (Some(mode), _) => {
                self.goal = Goal::Hold;
                self.mode = mode;
                self.otg.step_to_velocity(&[0.0; 3])
            }
            (None, Goal::Hold) => {
                self.mode = BaseState::MODE_IDLE;
                self.otg.step_to_velocity(&[0.0; 3])
            }
            (None, Goal::Pose(target)) => {
                self.mode = BaseState::MODE_POSE;
                return self.approach(&target);
            }
            (None, Goal::Velocity(body)) => {
                self.mode = BaseState::MODE_VELOCITY;
                let odom = self.odom_twist(&body);
                self.otg.step_to_velocity(&odom)
            }
        };
        let planned = match result {
            Ok((state, progress)) => {
                if progress == Progress::Arrived && stop.is_some() {
                    self.mode = stop.unwrap_or(self.mode);
                }
                state
            }
            // Unreachable with finite, checked inputs; brake rather than trust anything.
            Err(_) => {
                self.otg.reset(MotionState::at_rest(self.measured.position));
                return [0.0; 3];
            }
        };
        self.twist_for(&planned)
    }

    /// One period toward a pose target: the braking-curve twist from the measured pose, changed by at most
    /// one period's acceleration from the twist commanded last period. The command, not the measurement, is
    /// the start: a real base follows its commands with a lag (motor loops, CAN, the state stream: tens of ms),
    /// and stepping from the measured twist caps its acceleration at a * dt / lag (0.07 m/s^2 for 0.5 at
    /// 10 ms and 70 ms: on the Phoenix 6 driver's simulated base, pose targets were overshot by 0.3 m and
    /// never settled). A command that has parted from the measurement by more than [`PLAN_SLACK`] (the base
    /// pushed or blocked) starts again from the measurement. The trajectory generator is kept on the
    /// measured pose with the commanded velocity, so a stop or a velocity command goes on from here.
    fn approach(&mut self, target: &[f64; 3]) -> [f64; 3] {
        let limits = self.config.limits;
        let wanted = approach_twist(&self.measured.position, target, &limits);
        let (planned, measured) = (self.last_twist, self.body_twist(&self.measured.velocity));
        let parted = (0..3).any(|i| (planned[i] - measured[i]).abs() > PLAN_SLACK[i]);
        let from = if parted { measured } else { planned };
        // Clamped in the base frame, as the simulator's base (which recorded the demonstrations) limits its
        // own acceleration: the daemon reproduces its path (sim/tests/daemon_tracking.rs).
        let twist: [f64; 3] = std::array::from_fn(|i| {
            let dv = limits.acceleration[i] * self.config.dt;
            from[i] + (wanted[i] - from[i]).clamp(-dv, dv)
        });
        self.otg.reset(MotionState {
            position: self.measured.position,
            velocity: self.odom_twist(&twist),
            acceleration: [0.0; 3],
        });
        twist
    }

    /// A body-frame twist in odom at the measured heading.
    fn odom_twist(&self, body: &[f64; 3]) -> [f64; 3] {
        let (s, c) = self.measured.position[2].sin_cos();
        [
            c * body[0] - s * body[1],
            s * body[0] + c * body[1],
            body[2],
        ]
    }

    /// The planned odom velocity in the base frame, within the velocity limits.
    fn twist_for(&self, planned: &MotionState<3>) -> [f64; 3] {
        let l = &self.config.limits.velocity;
        let odom: [f64; 3] = std::array::from_fn(|i| planned.velocity[i].clamp(-l[i], l[i]));
        self.body_twist(&odom)
    }

    /// An odom-frame velocity in the base frame at the measured heading.
    fn body_twist(&self, odom: &[f64; 3]) -> [f64; 3] {
        let (s, c) = self.measured.position[2].sin_cos();
        [
            c * odom[0] + s * odom[1],
            -s * odom[0] + c * odom[1],
            odom[2],
        ]
    }

    /// The pose being tracked (the current pose when not tracking one).
    pub fn target(&self) -> [f64; 3] {
        match self.goal {
            Goal::Pose(t) => t,
            _ => self.measured.position,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bus::Time;

    /// A base that follows its body-twist commands a period late and through a first-order lag of `lag_s`
    /// (motor loops and CAN, as the Phoenix 6 driver's simulated base does), from rest at the origin; the
    /// controller drives it to `goal`. Returns (seconds until at rest within 1 cm and 0.01 rad, the largest
    /// overshoot past the goal along x).
    fn settle_with_lag(goal: [f64; 3], lag_s: f64) -> (Option<f64>, f64) {
        let config = BaseConfig::default();
        let dt = config.dt;
        let mut controller = BaseController::new(config);
        let (mut pose, mut velocity, mut pending) = ([0.0; 3], [0.0f64; 3], [0.0; 3]);
        let mut overshoot: f64 = 0.0;
        let mut settled = None;
        for step in 0..1000 {
            controller.observe(&BaseFeedback {
                stamp: Time::default(),
                pose,
                velocity,
            });
            if step == 0 {
                controller.set_goal(Goal::Pose(goal));
            }
            let body = std::mem::replace(&mut pending, controller.step(None));
            let (s, c) = pose[2].sin_cos();
            let odom = [
                c * body[0] - s * body[1],
                s * body[0] + c * body[1],
                body[2],
            ];
            for i in 0..3 {
                velocity[i] += (odom[i] - velocity[i]) * (dt / lag_s).min(1.0);
                pose[i] += velocity[i] * dt;
            }
            overshoot = overshoot.max(pose[0] - goal[0]);
            let near = (0..3).all(|i| (pose[i] - goal[i]).abs() < 0.01);
            let still = velocity.iter().all(|v| v.abs() < 0.01);
            match (near && still, settled) {
                (true, None) => settled = Some(step as f64 * dt),
                (false, Some(_)) => settled = None,
                _ => {}
            }
        }
        (settled, overshoot)
    }

    #[test]
    fn a_pose_is_reached_and_held_by_a_base_that_lags_its_commands() {
        // From rest, 0.5 m at 0.5 m/s^2 takes 2 s at best. Stepping from the measured twist (before session
        // 29) took 6.7 s with a 10 ms lag and never settled with 70 ms. Turning on the way: the twist is
        // limited in the base frame (as the simulator's base is), which turns with the base, so the course
        // bends and overshoots more, but it still settles.
        let cases = [
            ("straight", [0.5, -0.3, 0.0], 3.5, 0.04),
            ("turning", [0.5, -0.3, 0.8], 4.5, 0.12),
        ];
        for lag_s in [0.01, 0.07, 0.12] {
            for (how, goal, settle_within_s, overshoot_within_m) in cases {
                let (settled, overshoot) = settle_with_lag(goal, lag_s);
                let settled =
                    settled.unwrap_or_else(|| panic!("never settled {how}, {lag_s} s lag"));
                assert!(
                    settled < settle_within_s,
                    "settled after {settled} s {how}, {lag_s} s lag"
                );
                assert!(
                    overshoot < overshoot_within_m,
                    "overshot by {overshoot} m {how}, {lag_s} s lag"
                );
            }
        }
    }
}
