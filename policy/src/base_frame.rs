//! The frame the network sees the base's poses in. The wire carries them in odom (observation state and
//! action chunk, `bus::layout`); `odom` hands them to the network as they are, `robot` re-expresses every base
//! pose of a window (the observation frames' and the chunk's targets) in the frame of the base at the
//! newest observation, and turns a sampled chunk back into odom before it leaves the policy.
//!
//! Why `robot`: the cameras see the scene from the base, so where to drive is something an image says
//! relative to the base. In odom the network must also compose that with the base's pose (a rotation by
//! its heading), which a small network learns poorly from a hundred demonstrations once the base turns
//! (`cube_to_bin`, docs/results.md); and a real robot's odom starts wherever the robot was switched on,
//! not where every demonstration started. A `robot` policy is the same whatever odom says.

use serde::{Deserialize, Serialize};

/// Where the base's poses are expressed for the network.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum BaseFrame {
    /// As on the wire: odom.
    #[default]
    Odom,
    /// In the frame of the base at the newest observation frame.
    Robot,
}

/// The base pose's place in both the state and the action (`bus::layout`: base_x, base_y, base_theta).
const BASE: std::ops::Range<usize> = 0..3;

/// `pose` (x, y, theta in odom) in the frame of a base standing at `reference` (in odom). Theta is the plain
/// difference, not wrapped, so [`absolute`] gives back a target that had turned past a half turn.
pub fn relative(reference: [f64; 3], pose: [f64; 3]) -> [f64; 3] {
    let (s, c) = reference[2].sin_cos();
    let (dx, dy) = (pose[0] - reference[0], pose[1] - reference[1]);
    [c * dx + s * dy, -s * dx + c * dy, pose[2] - reference[2]]
}

/// The inverse of [`relative`]: a pose given in the frame of a base at `reference`, in odom.
pub fn absolute(reference: [f64; 3], pose: [f64; 3]) -> [f64; 3] {
    let (s, c) = reference[2].sin_cos();
    [
        reference[0] + c * pose[0] - s * pose[1],
        reference[1] + s * pose[0] + c * pose[1],
        reference[2] + pose[2],
    ]
}

/// The base pose of an observation state (or of an action row): its first three values.
fn base_pose_of(row: &[f32]) -> [f64; 3] {
    std::array::from_fn(|i| row[BASE.start + i] as f64)
}

fn rewrite(row: &mut [f32], f: impl Fn([f64; 3]) -> [f64; 3]) {
    let moved = f(base_pose_of(row));
    for (v, m) in row[BASE].iter_mut().zip(moved) {
        *v = m as f32;
    }
}

impl BaseFrame {
    /// What the window whose newest observation state is `newest` is expressed against: that state's base
    /// pose in the robot's frame (nothing in odom, which needs none).
    pub fn reference(self, newest: &[f32]) -> [f64; 3] {
        match self {
            BaseFrame::Odom => [0.0; 3],
            BaseFrame::Robot => base_pose_of(newest),
        }
    }

    /// Rewrites a row (a state or an action row, as on the wire) for the network; `reference` is the base pose
    /// of the newest observation frame of its window.
    pub fn to_network(self, reference: [f64; 3], row: &mut [f32]) {
        if self == BaseFrame::Robot {
            rewrite(row, |p| relative(reference, p));
        }
    }

    /// Rewrites a row the network produced back to the wire's odom.
    pub fn to_odom(self, reference: [f64; 3], row: &mut [f32]) {
        if self == BaseFrame::Robot {
            rewrite(row, |p| absolute(reference, p));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn the_layout_puts_the_base_pose_first_in_state_and_action() {
        let names = ["base_x", "base_y", "base_theta"];
        assert_eq!(bus::layout::STATE_NAMES[BASE], names);
        assert_eq!(bus::layout::ACTION_NAMES[BASE], names);
    }

    #[test]
    fn a_target_ahead_of_a_turned_base_is_ahead_in_its_frame() {
        // A base at (1, 2) facing +y; a target 0.5 m further along +y, turned a further 0.1 rad.
        let r = relative([1.0, 2.0, std::f64::consts::FRAC_PI_2], [1.0, 2.5, 1.6708]);
        assert!((r[0] - 0.5).abs() < 1e-12 && r[1].abs() < 1e-12, "{r:?}");
        assert!((r[2] - 0.1).abs() < 1e-4, "{r:?}");
    }

    #[test]
    fn odom_leaves_rows_alone() {
        let mut row = [0.3f32, -0.2, 0.5, 1.0];
        BaseFrame::Odom.to_network([1.0, 1.0, 1.0], &mut row);
        assert_eq!(row, [0.3, -0.2, 0.5, 1.0]);
    }

    proptest! {
        #[test]
        fn absolute_undoes_relative(
            r in prop::array::uniform3(-5.0f64..5.0),
            p in prop::array::uniform3(-5.0f64..5.0),
        ) {
            let back = absolute(r, relative(r, p));
            for i in 0..3 {
                prop_assert!((back[i] - p[i]).abs() < 1e-9, "{back:?} vs {p:?}");
            }
            // The distance to the reference is kept: a rigid motion.
            let rel = relative(r, p);
            prop_assert!((rel[0].hypot(rel[1]) - (p[0] - r[0]).hypot(p[1] - r[1])).abs() < 1e-9);
        }

        #[test]
        fn the_reference_itself_is_the_origin(r in prop::array::uniform3(-5.0f64..5.0)) {
            let mut row = [r[0] as f32, r[1] as f32, r[2] as f32, 0.7];
            BaseFrame::Robot.to_network(BaseFrame::Robot.reference(&row), &mut row);
            prop_assert!(row[..3].iter().all(|v| v.abs() < 1e-5), "{row:?}");
            prop_assert_eq!(row[3], 0.7);
        }
    }
}
