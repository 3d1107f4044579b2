//! Seeded disturbances of the commands an episode executes: short, smooth pushes of the base and hand targets,
//! as a teleoperator's hand wavers or a caster catches.
//!
//! Demonstrations collected through them (`teleop collect --disturb-rate`) follow DART (Laskey et al., 2017):
//! the robot is driven by the expert's command plus the push, the dataset records the expert's own command.
//! The expert steers by the world as it is (its goals are fixed from the robot's true pose), so after each
//! push the recorded commands show the way back: what a cloned policy needs when its own small errors have
//! carried it off the demonstrated path, and what clean demonstrations never show.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::stack::TeleopCommand;

/// How often and how hard the pushes come.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// Pushes started per second, on average (0: none).
    pub rate_per_s: f64,
    /// Standard deviation of a push of the base target, per axis (metres) and in heading (radians).
    pub base_m: f64,
    pub base_rad: f64,
    /// Standard deviation of a push of the hand target's position, per axis (metres).
    pub hand_m: f64,
}

impl Disturbance {
    /// The sizes a teleoperator's wavering has at `scale` 1: a few centimetres and a few degrees.
    pub fn with_scale(rate_per_s: f64, scale: f64) -> Self {
        Self {
            rate_per_s,
            base_m: 0.04 * scale,
            base_rad: 0.06 * scale,
            hand_m: 0.02 * scale,
        }
    }

    /// Refuses rates and sizes that are not finite and non-negative.
    pub fn check(&self) -> Result<(), String> {
        let values = [self.rate_per_s, self.base_m, self.base_rad, self.hand_m];
        if values.iter().all(|v| v.is_finite() && *v >= 0.0) {
            Ok(())
        } else {
            Err(format!(
                "a disturbance needs finite rates and sizes >= 0: {self:?}"
            ))
        }
    }
}

/// A push under way: its peak offsets (base x, y, theta; hand x, y, z), how long it lasts and how far in.
#[derive(Debug, Clone, Copy)]
struct Push {
    peak: [f64; 6],
    duration_s: f64,
    elapsed_s: f64,
}

/// The pushes of one episode, step by step at the policy rate.
pub struct DisturbanceProcess {
    spec: Disturbance,
    rng: ChaCha8Rng,
    push: Option<Push>,
}

/// A push lasts this long (seconds), drawn uniformly: long enough for the robot to follow it away.
const PUSH_SECONDS: std::ops::Range<f64> = 0.6..1.6;

impl DisturbanceProcess {
    /// The same `seed` gives the same pushes (episodes use their scene seed).
    pub fn new(spec: Disturbance, seed: u64) -> Self {
        Self {
            spec,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xD157_0000_0000_0000),
            push: None,
        }
    }

    /// The command to execute for `clean` over the next `dt` seconds: `clean` with the push under way added
    /// (a sine bump, so targets move away and back without jumps). The gripper is never pushed.
    pub fn apply(&mut self, clean: &TeleopCommand, dt: f64) -> TeleopCommand {
        if self.push.is_none() && self.rng.random::<f64>() < self.spec.rate_per_s * dt {
            let s = self.spec;
            let sizes = [s.base_m, s.base_m, s.base_rad, s.hand_m, s.hand_m, s.hand_m];
            self.push = Some(Push {
                peak: sizes.map(|size| size * self.rng.sample::<f64, _>(StandardNormal)),
                duration_s: self.rng.random_range(PUSH_SECONDS),
                elapsed_s: 0.0,
            });
        }
        let Some(push) = &mut self.push else {
            return *clean;
        };
        push.elapsed_s += dt;
        let shape = (std::f64::consts::PI * push.elapsed_s / push.duration_s)
            .sin()
            .max(0.0);
        let offset = push.peak.map(|p| p * shape);
        if push.elapsed_s >= push.duration_s {
            self.push = None;
        }
        let mut executed = *clean;
        for (target, o) in executed.base_target.iter_mut().zip(&offset[..3]) {
            *target += o;
        }
        for (target, o) in executed.arm_target.position.iter_mut().zip(&offset[3..]) {
            *target += o;
        }
        executed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use urdf::Pose;

    fn command() -> TeleopCommand {
        TeleopCommand {
            base_target: [1.0, 2.0, 0.5],
            arm_target: Pose {
                position: [0.5, 0.0, 0.1],
                quaternion: [0.0, 0.0, 0.0, 1.0],
            },
            gripper: 0.7,
        }
    }

    fn offsets(spec: Disturbance, seed: u64, steps: usize) -> Vec<[f64; 6]> {
        let mut p = DisturbanceProcess::new(spec, seed);
        let clean = command();
        (0..steps)
            .map(|_| {
                let e = p.apply(&clean, 0.1);
                assert_eq!(e.gripper, clean.gripper, "the gripper is never pushed");
                assert_eq!(e.arm_target.quaternion, clean.arm_target.quaternion);
                let b = e.base_target;
                let h = e.arm_target.position;
                [
                    b[0] - 1.0,
                    b[1] - 2.0,
                    b[2] - 0.5,
                    h[0] - 0.5,
                    h[1],
                    h[2] - 0.1,
                ]
            })
            .collect()
    }

    #[test]
    fn no_rate_executes_the_clean_command() {
        let spec = Disturbance::with_scale(0.0, 1.0);
        assert!(offsets(spec, 3, 500).iter().flatten().all(|o| *o == 0.0));
    }

    #[test]
    fn pushes_come_and_go_smoothly_and_the_seed_fixes_them() {
        let spec = Disturbance::with_scale(0.3, 1.0);
        let a = offsets(spec, 5, 3000);
        assert_eq!(a, offsets(spec, 5, 3000));
        assert_ne!(a, offsets(spec, 6, 3000));
        // Pushed part of the time, not all of it: about 0.3/s x 1.1 s of a 300 s run.
        let pushed = a.iter().filter(|o| o.iter().any(|v| *v != 0.0)).count();
        assert!(
            (600..=1400).contains(&pushed),
            "pushed {pushed} of 3000 steps"
        );
        // No jumps: a 0.1 s step moves a target by a fraction of the push's size.
        let biggest_step = a
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).abs())
            .fold(0.0, f64::max);
        assert!(biggest_step < 0.04, "a step of {biggest_step} m");
        // Sized as asked: the base's pushes peak at centimetres.
        let peak = a.iter().map(|o| o[0].abs()).fold(0.0, f64::max);
        assert!((0.02..0.2).contains(&peak), "peak {peak} m");
    }

    #[test]
    fn bad_sizes_are_refused() {
        assert!(Disturbance::with_scale(0.2, 1.0).check().is_ok());
        assert!(Disturbance::with_scale(f64::NAN, 1.0).check().is_err());
        assert!(Disturbance::with_scale(0.2, -1.0).check().is_err());
    }
}
