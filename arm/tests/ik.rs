//! IK acceptance: random reachable targets, limits, continuity of continuous joints, unreachable targets.

use arm::joints::{JointLimits, HOME};
use arm::IkSolver;
use urdf::Pose;

/// A small deterministic generator (SplitMix64) so the targets are the same on every run.
struct SplitMix(u64);
impl SplitMix {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn random_joints(rng: &mut SplitMix, limits: &JointLimits) -> [f64; 7] {
    std::array::from_fn(|i| {
        let (lo, hi) = limits.position[i].unwrap_or((-std::f64::consts::PI, std::f64::consts::PI));
        lo + rng.next_f64() * (hi - lo)
    })
}

#[test]
fn random_reachable_targets_converge_within_limits() {
    let solver = IkSolver::gen3();
    let limits = solver.limits().clone();
    let mut rng = SplitMix(7);
    let trials = 1000;
    let mut converged = 0;
    for _ in 0..trials {
        let target = solver.fk(&random_joints(&mut rng, &limits));
        let solution = solver.solve_with_restarts(&target, &HOME, 16);
        assert!(
            limits.contains(&solution.joints),
            "{solution:?} leaves the joint limits"
        );
        let reached = solver.fk(&solution.joints);
        if solution.converged {
            assert!(reached.distance_to(&target) <= 1e-3);
            assert!(reached.rotation_angle_to(&target).to_degrees() <= 0.5);
            converged += 1;
        }
    }
    let rate = converged as f64 / trials as f64;
    assert!(rate >= 0.995, "only {converged}/{trials} targets converged");
}

#[test]
fn nearby_targets_keep_continuous_joints_near_the_seed() {
    let solver = IkSolver::gen3();
    // Joint 3 sits at pi at home; a small move must not flip it to -pi.
    let mut seed = HOME;
    seed[2] = std::f64::consts::PI - 0.01;
    let start = solver.fk(&seed);
    let target = Pose {
        position: [
            start.position[0] + 0.03,
            start.position[1] - 0.02,
            start.position[2],
        ],
        quaternion: start.quaternion,
    };
    let solution = solver.solve(&target, &seed);
    assert!(solution.converged, "{solution:?}");
    for (i, (after, before)) in solution.joints.iter().zip(&seed).enumerate() {
        assert!(
            (after - before).abs() < 0.5,
            "joint {i} jumped: {solution:?}"
        );
    }
}

#[test]
fn unreachable_target_moves_as_close_as_possible_and_says_so() {
    let solver = IkSolver::gen3();
    let target = Pose {
        position: [2.0, 0.0, 0.3],
        quaternion: [0.5, 0.5, 0.5, 0.5],
    };
    let solution = solver.solve(&target, &HOME);
    assert!(!solution.converged);
    // Full stretch of the tool frame is 1.02 m from the shoulder: the best effort gets most of the way.
    let reached = solver.fk(&solution.joints);
    assert!(reached.distance_to(&target) < 1.2, "{solution:?}");
    assert!((solution.position_error_m - reached.distance_to(&target)).abs() < 1e-9);
    assert!(solver.limits().contains(&solution.joints));
}
