//! Online trajectory generation shared by the base daemon (x, y, theta) and the arm daemon (seven joints).
//!
//! A thin layer over `rsruckig` (a Rust port of Ruckig, the generator TidyBot++ uses): each control tick moves
//! the state one period along the time-optimal trajectory from wherever it is (position, velocity,
//! acceleration) to the newest target, with every axis arriving at the same time. Jerk is unlimited (a
//! second-order profile), as in docs/spec/stack.md: velocity and acceleration limits only. A new target at any tick
//! replans from the current state, so interruptions are smooth and stay within the limits.

use rsruckig::prelude::*;

pub mod approach;
pub use approach::{approach_speed, approach_twist, wrap_angle};

/// Per-axis limits (units of the axis per second, per second squared).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits<const N: usize> {
    pub velocity: [f64; N],
    pub acceleration: [f64; N],
}

/// Position, velocity and acceleration of every axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionState<const N: usize> {
    pub position: [f64; N],
    pub velocity: [f64; N],
    pub acceleration: [f64; N],
}

impl<const N: usize> MotionState<N> {
    /// Standing still at `position`.
    pub fn at_rest(position: [f64; N]) -> Self {
        Self {
            position,
            velocity: [0.0; N],
            acceleration: [0.0; N],
        }
    }

    pub fn is_still(&self) -> bool {
        self.velocity.iter().all(|v| v.abs() < 1e-9)
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum OtgError {
    #[error("a target or limit is not finite")]
    NotFinite,
    #[error("no trajectory: {0}")]
    Ruckig(String),
}

/// Whether the last step reached the target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    Moving,
    Arrived,
}

pub struct Otg<const N: usize> {
    ruckig: Ruckig<N, ThrowErrorHandler>,
    input: InputParameter<N>,
    output: OutputParameter<N>,
    limits: Limits<N>,
    dt: f64,
}

impl<const N: usize> Otg<N> {
    /// A generator stepping by `dt` seconds under `limits`, at rest at `start`.
    pub fn new(limits: Limits<N>, dt: f64, start: [f64; N]) -> Self {
        let mut otg = Self {
            ruckig: Ruckig::new(None, dt),
            input: InputParameter::new(None),
            output: OutputParameter::new(None),
            limits,
            dt,
        };
        for i in 0..N {
            otg.input.max_velocity[i] = limits.velocity[i];
            otg.input.max_acceleration[i] = limits.acceleration[i];
            otg.input.max_jerk[i] = f64::INFINITY;
        }
        otg.reset(MotionState::at_rest(start));
        otg
    }

    /// Each axis on its own time-optimal profile instead of all arriving together: what joint-position
    /// servos do (the simulated Gen3's and the in-process stand-in the demonstrations were recorded through),
    /// so the same targets give the same tool path.
    pub fn independent_axes(mut self) -> Self {
        self.input.synchronization = Synchronization::None;
        self
    }

    pub fn limits(&self) -> &Limits<N> {
        &self.limits
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Continues from `state` (e.g. the measured one, after a hold or at start-up).
    pub fn reset(&mut self, state: MotionState<N>) {
        for i in 0..N {
            self.input.current_position[i] = state.position[i];
            self.input.current_velocity[i] = state.velocity[i];
            self.input.current_acceleration[i] = state.acceleration[i];
        }
        self.ruckig.reset();
    }

    pub fn state(&self) -> MotionState<N> {
        MotionState {
            position: std::array::from_fn(|i| self.input.current_position[i]),
            velocity: std::array::from_fn(|i| self.input.current_velocity[i]),
            acceleration: std::array::from_fn(|i| self.input.current_acceleration[i]),
        }
    }

    /// One period toward standing still at `target`.
    pub fn step_to_position(
        &mut self,
        target: &[f64; N],
    ) -> Result<(MotionState<N>, Progress), OtgError> {
        if !target.iter().all(|v| v.is_finite()) {
            return Err(OtgError::NotFinite);
        }
        self.input.control_interface = ControlInterface::Position;
        for (i, &t) in target.iter().enumerate() {
            self.input.target_position[i] = t;
            self.input.target_velocity[i] = 0.0;
            self.input.target_acceleration[i] = 0.0;
        }
        self.advance()
    }

    /// One period toward moving at `velocity` (teleop velocity commands; zero brakes to a stop).
    pub fn step_to_velocity(
        &mut self,
        velocity: &[f64; N],
    ) -> Result<(MotionState<N>, Progress), OtgError> {
        if !velocity.iter().all(|v| v.is_finite()) {
            return Err(OtgError::NotFinite);
        }
        self.input.control_interface = ControlInterface::Velocity;
        for (i, &v) in velocity.iter().enumerate() {
            let limit = self.limits.velocity[i];
            self.input.target_velocity[i] = v.clamp(-limit, limit);
            self.input.target_acceleration[i] = 0.0;
        }
        self.advance()
    }

    fn advance(&mut self) -> Result<(MotionState<N>, Progress), OtgError> {
        let result = self
            .ruckig
            .update(&self.input, &mut self.output)
            .map_err(|e| OtgError::Ruckig(e.to_string()))?;
        let progress = match result {
            RuckigResult::Working => Progress::Moving,
            RuckigResult::Finished => Progress::Arrived,
            other => return Err(OtgError::Ruckig(format!("{other:?}"))),
        };
        self.output.pass_to_input(&mut self.input);
        Ok((self.state(), progress))
    }

    /// Duration of the trajectory planned by the last step (seconds from that step's start).
    pub fn planned_duration(&self) -> f64 {
        self.output.trajectory.get_duration()
    }
}

/// The time-optimal duration of a rest-to-rest move of one axis over `distance` (the bang-coast-bang profile):
/// what a synchronised multi-axis move must match on its slowest axis.
pub fn rest_to_rest_time(distance: f64, v_max: f64, a_max: f64) -> f64 {
    let d = distance.abs();
    if d >= v_max * v_max / a_max {
        d / v_max + v_max / a_max
    } else {
        2.0 * (d / a_max).sqrt()
    }
}
