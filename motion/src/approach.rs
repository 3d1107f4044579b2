//! Driving a holonomic base to a pose by feedback: at every tick, per axis, the fastest speed from which it
//! can still stop on the target (the braking curve of the time-optimal profile, evaluated from where the base
//! measures itself to be). The base daemon's pose mode and the simulator's in-process stand-in for it both run
//! this, so a demonstration recorded in-process and a policy's rollout over the bus move the base alike.

use crate::Limits;

/// `angle` in (-pi, pi].
pub fn wrap_angle(angle: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut a = angle.rem_euclid(two_pi);
    if a > std::f64::consts::PI {
        a -= two_pi;
    }
    a
}

/// Per-axis speed toward a target `error` away that can still stop on it: the braking curve sqrt(2 a d) with
/// 5 % to spare, limited by the velocity limit, and linear near the target so the axis settles instead of
/// chattering.
pub fn approach_speed(error: f64, v_max: f64, a_max: f64) -> f64 {
    const SETTLE_GAIN: f64 = 3.0;
    let d = error.abs();
    error.signum()
        * v_max
            .min((2.0 * a_max * d).sqrt() * 0.95)
            .min(SETTLE_GAIN * d)
}

/// The body-frame twist (forward, left, counter-clockwise) that takes a base at `pose` (x, y, theta in its
/// odometry frame) toward `target` with every axis on its own [`approach_speed`], the heading the short way.
pub fn approach_twist(pose: &[f64; 3], target: &[f64; 3], limits: &Limits<3>) -> [f64; 3] {
    let [x, y, theta] = *pose;
    let error = [target[0] - x, target[1] - y, wrap_angle(target[2] - theta)];
    let odom: [f64; 3] = std::array::from_fn(|i| {
        approach_speed(error[i], limits.velocity[i], limits.acceleration[i])
    });
    let (s, c) = theta.sin_cos();
    [
        c * odom[0] + s * odom[1],
        -s * odom[0] + c * odom[1],
        odom[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_angle_lands_in_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(3.0 * PI + 0.1) - (-PI + 0.1)).abs() < 1e-12);
        assert!((wrap_angle(0.3) - 0.3).abs() < 1e-15);
    }

    #[test]
    fn the_approach_brakes_in_time_and_settles() {
        let (v_max, a_max) = (0.5, 0.5);
        assert_eq!(approach_speed(2.0, v_max, a_max), v_max);
        assert_eq!(approach_speed(0.0, v_max, a_max), 0.0);
        // Within the braking distance of the target the speed is one the axis can still stop from.
        let d = 0.1;
        let v = approach_speed(-d, v_max, a_max);
        assert!(v < 0.0 && v * v / (2.0 * a_max) <= d, "{v}");
    }

    #[test]
    fn the_twist_is_in_the_body_frame_and_turns_the_short_way() {
        let limits = Limits {
            velocity: [0.5, 0.5, 1.57],
            acceleration: [0.5, 0.5, 1.57],
        };
        // Facing +y, a target straight ahead in odom y is forward in the body frame.
        let twist = approach_twist(&[0.0, 0.0, PI / 2.0], &[0.0, 2.0, PI / 2.0], &limits);
        assert!(
            (twist[0] - 0.5).abs() < 1e-12 && twist[1].abs() < 1e-12,
            "{twist:?}"
        );
        assert_eq!(
            approach_twist(&[1.0, 2.0, 0.5], &[1.0, 2.0, 0.5], &limits),
            [0.0; 3]
        );
        // From heading 3 rad to -3 rad is 0.28 rad counter-clockwise, not 6 clockwise.
        let turn = approach_twist(&[0.0, 0.0, 3.0], &[0.0, 0.0, -3.0], &limits);
        assert!(turn[2] > 0.0, "{turn:?}");
    }
}
