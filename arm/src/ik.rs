//! Inverse kinematics of the Gen3 on the URDF chain: damped least squares from the current joints with a
//! null-space pull to the home posture.
//!
//! Why our own loop rather than `k::JacobianIkSolver`: `k` applies no limits to continuous joints (it returns
//! 7.6 rad for joint 3, see docs/spec/robot.md section 8), has no null-space weighting per joint and no "best effort"
//! answer for unreachable targets. Here every iterate is clamped to the revolute limits, continuous joints stay
//! within half a turn of the seed, and an unreachable target returns the closest pose found with
//! `converged: false`.

use serde::Serialize;
use urdf::kinematics::na;
use urdf::{ArmFrame, ArmKinematics, ModelError, Pose, RobotModel};

use crate::joints::{JointLimits, HOME};

/// Task-space error of one iterate.
struct Residual {
    position: na::Vector3<f64>,
    rotation: na::Vector3<f64>,
}

impl Residual {
    fn converged(&self, cfg: &IkConfig) -> bool {
        self.position.norm() <= cfg.position_tolerance
            && self.rotation.norm() <= cfg.rotation_tolerance
    }

    /// The squared weighted error: the quantity each least-squares step minimises (rotation rows scaled by
    /// `rotation_weight`), so accepting a step and computing it agree on what "better" means.
    fn score(&self, cfg: &IkConfig) -> f64 {
        self.position.norm_squared() + (cfg.rotation_weight * self.rotation.norm()).powi(2)
    }
}

/// Tuning of the solver; the defaults meet the acceptance tolerances (1 mm, 0.5 deg) with margin.
#[derive(Debug, Clone, PartialEq)]
pub struct IkConfig {
    pub max_iterations: usize,
    /// Converged when the position error is below this (metres) ...
    pub position_tolerance: f64,
    /// ... and the rotation error below this (radians).
    pub rotation_tolerance: f64,
    /// Damping of the least-squares step; trades speed near the solution for stability near singularities.
    pub damping: f64,
    /// Gain of the pull toward `rest` in the Jacobian's null space (per iteration, dimensionless).
    pub nullspace_gain: f64,
    /// The posture the redundant degree of freedom is pulled toward.
    pub rest: [f64; 7],
    /// Largest task-space correction asked for in one iteration (metres, radians): keeps steps in the region
    /// where the linearisation holds.
    pub max_position_step: f64,
    pub max_rotation_step: f64,
    /// Weight of rotation error against position error (metres per radian) when comparing iterates.
    pub rotation_weight: f64,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            position_tolerance: 1e-4,
            rotation_tolerance: 1e-3,
            damping: 0.01,
            nullspace_gain: 0.05,
            rest: HOME,
            max_position_step: 0.1,
            max_rotation_step: 0.4,
            rotation_weight: 0.2,
        }
    }
}

/// The solver's answer; `converged: false` means the joints give the closest pose it found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IkSolution {
    pub joints: [f64; 7],
    pub position_error_m: f64,
    pub rotation_error_deg: f64,
    pub converged: bool,
    pub iterations: usize,
}

/// IK for one arm frame (normally the 2F-85 `tool_frame`), targets in the arm's `base_link`.
/// Not `Clone`: `k` chains share their nodes between clones, so two copies would race on one state.
pub struct IkSolver {
    kinematics: ArmKinematics,
    limits: JointLimits,
    config: IkConfig,
}

impl IkSolver {
    pub fn new(model: &RobotModel, frame: ArmFrame, config: IkConfig) -> Result<Self, ModelError> {
        Ok(Self {
            kinematics: ArmKinematics::new(model, frame)?,
            limits: JointLimits::from_model(model)?,
            config,
        })
    }

    /// The stack's arm with the default configuration, solving for `tool_frame`.
    pub fn gen3() -> Self {
        // The embedded URDF is covered by tests; failing here is a build defect.
        Self::new(&RobotModel::tidybot(), ArmFrame::Tool, IkConfig::default())
            .expect("the embedded URDF has the Gen3 chain")
    }

    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }

    pub fn config(&self) -> &IkConfig {
        &self.config
    }

    pub fn fk(&self, q: &[f64; 7]) -> Pose {
        self.kinematics.fk(q)
    }

    /// Solves for `target` starting from `seed` (normally the current joints). Continuous joints of the answer
    /// lie within half a turn of the seed's, revolute joints within their limits.
    ///
    /// Levenberg-Marquardt: a step is kept only if it lowers the weighted error; the damping shrinks after a
    /// kept step and grows after a rejected one, so the solver is fast near the solution and stable near
    /// singularities and limits.
    pub fn solve(&self, target: &Pose, seed: &[f64; 7]) -> IkSolution {
        let cfg = &self.config;
        let goal = target.to_isometry();
        let mut q = self.limits.clamp(seed);
        let mut current = self.residual(&goal, &q);
        let mut damping = cfg.damping;
        let mut iterations = 0;
        while iterations < cfg.max_iterations && !current.converged(cfg) {
            iterations += 1;
            let candidate = self.step(&q, &current, damping);
            let next = self.residual(&goal, &candidate);
            if next.score(cfg) < current.score(cfg) {
                q = candidate;
                current = next;
                damping = (damping * 0.5).max(cfg.damping * 0.01);
            } else {
                damping *= 4.0;
                if damping > 100.0 {
                    // Even tiny steps do not help: a local minimum (or the target is out of reach).
                    break;
                }
            }
        }
        IkSolution {
            joints: self.limits.unwrap_near(&q, seed),
            position_error_m: current.position.norm(),
            rotation_error_deg: current.rotation.norm().to_degrees(),
            converged: current.converged(cfg),
            iterations,
        }
    }

    /// Like [`IkSolver::solve`], then from `restarts` extra seeds spread over the joint space when the first
    /// attempt does not converge (for a target far from any known posture, e.g. from the command line).
    pub fn solve_with_restarts(
        &self,
        target: &Pose,
        seed: &[f64; 7],
        restarts: usize,
    ) -> IkSolution {
        let mut best = self.solve(target, seed);
        for k in 0..restarts {
            if best.converged {
                break;
            }
            let candidate = self.solve(target, &self.restart_seed(seed, k));
            let w = self.config.rotation_weight;
            let score = |s: &IkSolution| {
                s.position_error_m.powi(2) + (s.rotation_error_deg.to_radians() * w).powi(2)
            };
            if candidate.converged || score(&candidate) < score(&best) {
                best = candidate;
            }
        }
        best
    }

    /// Task-space error of the frame at joints `q` from `goal` (base_link; rotation as a scaled axis). Leaves the
    /// chain at `q`, which [`IkSolver::step`] relies on for the Jacobian.
    fn residual(&self, goal: &na::Isometry3<f64>, q: &[f64; 7]) -> Residual {
        let chain = self.kinematics.chain();
        chain.set_joint_positions_unchecked(q);
        let current = chain.end_transform();
        Residual {
            position: goal.translation.vector - current.translation.vector,
            rotation: (goal.rotation * current.rotation.inverse()).scaled_axis(),
        }
    }

    /// One damped-least-squares step toward `residual` (capped in size) plus the null-space pull toward rest.
    /// Joints at a limit that the step would push further out are frozen for the step, so the others take up
    /// the motion instead of the step being clipped away.
    fn step(&self, q: &[f64; 7], residual: &Residual, damping: f64) -> [f64; 7] {
        let cfg = &self.config;
        let (ep, er) = (residual.position.norm(), residual.rotation.norm());
        let mut error = na::Vector6::zeros();
        error.fixed_rows_mut::<3>(0).copy_from(
            &(residual.position * (cfg.max_position_step / ep.max(cfg.max_position_step))),
        );
        error.fixed_rows_mut::<3>(3).copy_from(
            &(residual.rotation * (cfg.max_rotation_step / er.max(cfg.max_rotation_step))),
        );
        let w = cfg.rotation_weight;
        error.fixed_rows_mut::<3>(3).scale_mut(w);
        let mut full: na::SMatrix<f64, 6, 7> = k::jacobian(self.kinematics.chain())
            .fixed_slice::<6, 7>(0, 0)
            .into();
        full.fixed_rows_mut::<3>(3).scale_mut(w);
        let rest = self.limits.unwrap_near(&cfg.rest, q);
        let pull = na::SVector::<f64, 7>::from_fn(|i, _| cfg.nullspace_gain * (rest[i] - q[i]));
        let mut jacobian = full;
        let mut dq = na::SVector::<f64, 7>::zeros();
        for _ in 0..2 {
            let jjt =
                jacobian * jacobian.transpose() + na::Matrix6::identity() * (damping * damping);
            let Some(jjt_inv) = jjt.try_inverse() else {
                return *q;
            };
            let pseudo_inverse = jacobian.transpose() * jjt_inv;
            let nullspace = na::SMatrix::<f64, 7, 7>::identity() - pseudo_inverse * jacobian;
            dq = pseudo_inverse * error + nullspace * pull;
            let mut frozen = false;
            for i in 0..7 {
                if let Some((lo, hi)) = self.limits.position[i] {
                    let outward =
                        (q[i] >= hi - 1e-9 && dq[i] > 0.0) || (q[i] <= lo + 1e-9 && dq[i] < 0.0);
                    if outward && jacobian.column(i).norm() > 0.0 {
                        jacobian.column_mut(i).fill(0.0);
                        frozen = true;
                    }
                }
            }
            if !frozen {
                break;
            }
        }
        self.limits.clamp(&std::array::from_fn(|i| q[i] + dq[i]))
    }

    /// A deterministic restart seed: the seed with its joints turned by golden-ratio fractions of their range,
    /// so successive restarts cover the space evenly without a random generator.
    fn restart_seed(&self, seed: &[f64; 7], k: usize) -> [f64; 7] {
        const GOLDEN: f64 = 0.618_033_988_749_895;
        let limits = &self.limits;
        limits.clamp(&std::array::from_fn(|i| {
            let u = ((k as f64 + 1.0) * GOLDEN * (i as f64 + 1.0)).fract();
            match limits.position[i] {
                Some((lo, hi)) => lo + u * (hi - lo),
                None => seed[i] + (u - 0.5) * std::f64::consts::TAU,
            }
        }))
    }
}
