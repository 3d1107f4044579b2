//! The trajectory generator never leaves its limits, whatever the targets and interruptions, and a move from
//! rest to a still target takes the time-optimal time.

use motion::{rest_to_rest_time, Limits, MotionState, Otg, Progress};
use proptest::prelude::*;

const DT: f64 = 0.01;

fn base_limits() -> Limits<3> {
    Limits {
        velocity: [0.5, 0.5, 1.57],
        acceleration: [0.5, 0.5, 1.57],
    }
}

fn arm_limits() -> Limits<7> {
    Limits {
        velocity: [1.3963, 1.3963, 1.3963, 1.3963, 1.2218, 1.2218, 1.2218],
        acceleration: [4.1888, 4.1888, 4.1888, 4.1888, 7.854, 7.854, 7.854],
    }
}

fn assert_within<const N: usize>(
    s: &MotionState<N>,
    prev: &MotionState<N>,
    l: &Limits<N>,
) -> Result<(), TestCaseError> {
    for i in 0..N {
        let v = s.velocity[i];
        prop_assert!(
            v.abs() <= l.velocity[i] * (1.0 + 1e-6) + 1e-9,
            "axis {i}: speed {v}"
        );
        let a = (v - prev.velocity[i]) / DT;
        prop_assert!(
            a.abs() <= l.acceleration[i] * (1.0 + 1e-6) + 1e-6,
            "axis {i}: acceleration {a}"
        );
        prop_assert!(s.position[i].is_finite());
    }
    Ok(())
}

/// A sequence of (target, ticks before the next one) and whether each is a velocity command.
fn plan<const N: usize>(range: f64) -> impl Strategy<Value = Vec<([f64; N], usize, bool)>> {
    proptest::collection::vec(
        (
            proptest::array::uniform(-range..range),
            1usize..200,
            proptest::bool::weighted(0.2),
        ),
        1..8,
    )
}

fn run_plan<const N: usize>(
    limits: Limits<N>,
    plan: &[([f64; N], usize, bool)],
) -> Result<(), TestCaseError> {
    let mut otg = Otg::new(limits, DT, [0.0; N]);
    let mut prev = otg.state();
    for (target, ticks, velocity_mode) in plan {
        for _ in 0..*ticks {
            let (state, _) = if *velocity_mode {
                otg.step_to_velocity(target).unwrap()
            } else {
                otg.step_to_position(target).unwrap()
            };
            assert_within(&state, &prev, &limits)?;
            prev = state;
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn base_trajectories_stay_within_limits(plan in plan::<3>(3.0)) {
        run_plan(base_limits(), &plan)?;
    }

    #[test]
    fn arm_trajectories_stay_within_limits(plan in plan::<7>(3.0)) {
        run_plan(arm_limits(), &plan)?;
    }

    #[test]
    fn rest_to_rest_moves_are_time_optimal_and_synchronised(target in proptest::array::uniform3(-2.0..2.0f64)) {
        let limits = base_limits();
        prop_assume!(target.iter().any(|t| t.abs() > 0.05));
        let mut otg = Otg::new(limits, DT, [0.0; 3]);
        let optimal = (0..3)
            .map(|i| rest_to_rest_time(target[i], limits.velocity[i], limits.acceleration[i]))
            .fold(0.0, f64::max);
        let mut ticks = 0;
        loop {
            let (state, progress) = otg.step_to_position(&target).unwrap();
            ticks += 1;
            if progress == Progress::Arrived {
                for (reached, wanted) in state.position.iter().zip(&target) {
                    prop_assert!((reached - wanted).abs() < 1e-6);
                }
                break;
            }
            prop_assert!(ticks < 10_000);
        }
        let took = ticks as f64 * DT;
        prop_assert!((took - optimal).abs() <= 0.05 * optimal + DT, "took {took} s, optimal {optimal} s");
    }
}

#[test]
fn non_finite_targets_are_errors_not_motion() {
    let mut otg = Otg::new(base_limits(), DT, [1.0, 2.0, 3.0]);
    assert!(otg.step_to_position(&[f64::NAN, 0.0, 0.0]).is_err());
    assert!(otg.step_to_velocity(&[0.0, f64::INFINITY, 0.0]).is_err());
    assert_eq!(otg.state(), MotionState::at_rest([1.0, 2.0, 3.0]));
}

/// Time at which each axis first comes within 1e-6 of its target, from rest at zero.
fn arrival_times<const N: usize>(mut otg: Otg<N>, target: [f64; N]) -> [f64; N] {
    let mut arrived = [f64::NAN; N];
    for step in 1..2000 {
        let (state, _) = otg.step_to_position(&target).unwrap();
        for i in 0..N {
            if arrived[i].is_nan() && (state.position[i] - target[i]).abs() < 1e-6 {
                arrived[i] = step as f64 * DT;
            }
        }
    }
    arrived
}

#[test]
fn independent_axes_each_arrive_in_their_own_time_optimal_time() {
    let limits = base_limits();
    let target = [1.0, 0.1, 0.0];
    let together = arrival_times(Otg::new(limits, DT, [0.0; 3]), target);
    let apart = arrival_times(Otg::new(limits, DT, [0.0; 3]).independent_axes(), target);
    let short = rest_to_rest_time(0.1, limits.velocity[1], limits.acceleration[1]);
    let long = rest_to_rest_time(1.0, limits.velocity[0], limits.acceleration[0]);
    // Synchronised, the short axis is slowed to arrive with the long one; independent, it arrives early.
    assert!(
        (together[1] - together[0]).abs() <= 2.0 * DT,
        "{together:?}"
    );
    assert!((apart[1] - short).abs() <= 2.0 * DT, "{apart:?} vs {short}");
    assert!((apart[0] - long).abs() <= 2.0 * DT, "{apart:?} vs {long}");
}
