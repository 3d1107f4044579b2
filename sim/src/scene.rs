//! What a seed and a task put where. Everything random in an episode is drawn here (or in the expert, from its
//! own stream), from a ChaCha generator, so a seed names one scene on every machine.

use std::f64::consts::PI;
use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Sizes of the props (metres).
pub mod props {
    /// Half the cube's edge (a 5 cm cube: the 2F-85 opens to 8.5 cm).
    pub const CUBE_HALF: f64 = 0.025;
    /// Bin: outer half-extent (square), wall height, wall and bottom thickness.
    pub const BIN_HALF: f64 = 0.15;
    pub const BIN_HEIGHT: f64 = 0.12;
    pub const BIN_WALL: f64 = 0.012;
    /// Table: top half-extents, top thickness, height of the top surface, leg half-width.
    pub const TABLE_HALF: [f64; 2] = [0.40, 0.25];
    pub const TABLE_TOP: f64 = 0.03;
    pub const TABLE_HEIGHT: f64 = 0.45;
    pub const TABLE_LEG_HALF: f64 = 0.02;
}

/// The tasks the simulator judges.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// The cube starts 0.5-1.5 m beyond the arm's reach; it must end inside the bin.
    CubeToBin,
    /// The cube starts within reach; it must be lifted 10 cm.
    LiftCube,
}

impl Task {
    pub const ALL: [Task; 2] = [Task::CubeToBin, Task::LiftCube];

    pub fn name(self) -> &'static str {
        match self {
            Task::CubeToBin => "cube_to_bin",
            Task::LiftCube => "lift_cube",
        }
    }

    /// The episode time limit (simulated seconds).
    pub fn time_limit_s(self) -> f64 {
        match self {
            Task::CubeToBin => 60.0,
            Task::LiftCube => 20.0,
        }
    }

    /// The instruction stored with demonstrations (LeRobot `tasks`).
    pub fn instruction(self) -> &'static str {
        match self {
            Task::CubeToBin => "drive to the red cube, pick it up and put it in the blue bin",
            Task::LiftCube => "pick up the red cube",
        }
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Task {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Task::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .ok_or_else(|| format!("unknown task `{s}` (expected cube_to_bin or lift_cube)"))
    }
}

/// A pose on the floor: (x, y) in the odometry frame and a yaw.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Placement {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Placement {
    pub fn distance_to(&self, other: &Placement) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }
}

/// One episode's scene. The robot always starts at the odometry origin facing +x (the frame resets at episode
/// start); the world is placed around it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneSpec {
    pub task: Task,
    pub seed: u64,
    pub cube: Placement,
    pub bin: Placement,
    pub table: Placement,
}

/// Where the arm picks from: the cube this far ahead of the base centre is a comfortable top-down grasp.
pub const REACH_DISTANCE: f64 = 0.60;

impl SceneSpec {
    pub fn generate(task: Task, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5CE2_E000_0000_0000);
        // A placement at a random distance and bearing from the robot's start, with a random yaw.
        let polar =
            |rng: &mut ChaCha8Rng, r: std::ops::Range<f64>, bearing: std::ops::Range<f64>| {
                let r = rng.random_range(r);
                let bearing = rng.random_range(bearing);
                Placement {
                    x: r * bearing.cos(),
                    y: r * bearing.sin(),
                    yaw: rng.random_range(-PI..PI),
                }
            };
        let (cube, bin) = match task {
            Task::CubeToBin => {
                // The base must drive 0.5-1.5 m before the cube is at the reach distance; the bearing keeps it
                // in the base camera's view at the start.
                let cube = polar(
                    &mut rng,
                    REACH_DISTANCE + 0.5..REACH_DISTANCE + 1.2,
                    -0.35..0.35,
                );
                // The bin: elsewhere in front, at least 0.6 m from the cube.
                let bin = loop {
                    let candidate = polar(&mut rng, 1.1..1.9, -0.6..0.6);
                    if candidate.distance_to(&cube) >= 0.6 {
                        break candidate;
                    }
                };
                (cube, bin)
            }
            Task::LiftCube => {
                let cube = polar(
                    &mut rng,
                    REACH_DISTANCE - 0.05..REACH_DISTANCE + 0.05,
                    -0.25..0.25,
                );
                let bin = polar(&mut rng, 1.2..1.6, 0.5..1.0);
                (cube, bin)
            }
        };
        let table = Self::table_behind(&mut rng, &[cube, bin]);
        Self {
            task,
            seed,
            cube,
            bin,
            table,
        }
    }

    /// The table stands beyond the objects, as furniture the cameras see (and an obstacle nothing drives into).
    fn table_behind(rng: &mut ChaCha8Rng, objects: &[Placement]) -> Placement {
        let far = objects.iter().map(|p| p.x.hypot(p.y)).fold(0.0, f64::max);
        let bearing: f64 = rng.random_range(-0.5..0.5);
        let r = far + rng.random_range(0.7..1.1);
        Placement {
            x: r * bearing.cos(),
            y: r * bearing.sin(),
            yaw: bearing + rng.random_range(-0.3..0.3),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_scene_and_seeds_differ() {
        let a = SceneSpec::generate(Task::CubeToBin, 3);
        assert_eq!(a, SceneSpec::generate(Task::CubeToBin, 3));
        assert_ne!(a, SceneSpec::generate(Task::CubeToBin, 4));
    }

    #[test]
    fn cube_to_bin_needs_a_drive_and_lift_cube_does_not() {
        for seed in 0..200 {
            let s = SceneSpec::generate(Task::CubeToBin, seed);
            let drive = s.cube.x.hypot(s.cube.y) - REACH_DISTANCE;
            assert!((0.5..=1.5).contains(&drive), "seed {seed}: drive {drive}");
            assert!(s.cube.distance_to(&s.bin) >= 0.6);
            let l = SceneSpec::generate(Task::LiftCube, seed);
            assert!((l.cube.x.hypot(l.cube.y) - REACH_DISTANCE).abs() <= 0.05);
        }
    }

    #[test]
    fn task_names_round_trip() {
        for t in Task::ALL {
            assert_eq!(t.name().parse::<Task>().unwrap(), t);
        }
        assert!("stack_blocks".parse::<Task>().is_err());
    }
}
