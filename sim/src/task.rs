//! Judging an episode: the success predicate of each task and the metrics reported per episode.

use serde::Serialize;

use crate::math::Vec3;
use crate::physics::inside_bin;
use crate::scene::{SceneSpec, Task};

/// How high `lift_cube` wants the cube (metres above where it started).
pub const LIFT_HEIGHT: f64 = 0.10;
/// The cube counts as settled in the bin below this speed (m/s).
const SETTLED_SPEED: f32 = 0.05;

/// What the judge looks at each control tick.
pub struct Snapshot {
    pub time_s: f64,
    pub cube: Vec3,
    pub cube_speed: f32,
    pub holding: bool,
    pub base_pose: [f64; 3],
}

/// Per-episode metrics (`sim/judge` answers with these, `sim expert` sums them).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeMetrics {
    pub task: Task,
    pub seed: u64,
    pub success: bool,
    /// Simulated time at which the task was first judged done.
    pub success_time_s: Option<f64>,
    pub elapsed_s: f64,
    pub timed_out: bool,
    /// Path length driven by the base (metres).
    pub base_distance_m: f64,
    /// Highest the cube got above its start (metres).
    pub max_cube_lift_m: f64,
    pub grasps: u32,
    pub releases: u32,
    pub cube_final: [f64; 3],
}

pub struct Judge {
    spec: SceneSpec,
    cube_start_z: f32,
    last_base: Option<[f64; 3]>,
    was_holding: bool,
    metrics: EpisodeMetrics,
}

impl Judge {
    pub fn new(spec: &SceneSpec, cube_start: Vec3) -> Self {
        Self {
            spec: spec.clone(),
            cube_start_z: cube_start.z,
            last_base: None,
            was_holding: false,
            metrics: EpisodeMetrics {
                task: spec.task,
                seed: spec.seed,
                success: false,
                success_time_s: None,
                elapsed_s: 0.0,
                timed_out: false,
                base_distance_m: 0.0,
                max_cube_lift_m: 0.0,
                grasps: 0,
                releases: 0,
                cube_final: [
                    cube_start.x as f64,
                    cube_start.y as f64,
                    cube_start.z as f64,
                ],
            },
        }
    }

    /// Whether the task's goal holds in `s` right now.
    pub fn goal_holds(&self, s: &Snapshot) -> bool {
        match self.spec.task {
            Task::CubeToBin => {
                !s.holding && s.cube_speed < SETTLED_SPEED && inside_bin(&self.spec.bin, s.cube)
            }
            Task::LiftCube => s.holding && (s.cube.z - self.cube_start_z) as f64 >= LIFT_HEIGHT,
        }
    }

    pub fn update(&mut self, s: &Snapshot) {
        let holds = self.goal_holds(s);
        let m = &mut self.metrics;
        m.elapsed_s = s.time_s;
        if let Some(last) = self.last_base {
            m.base_distance_m += (s.base_pose[0] - last[0]).hypot(s.base_pose[1] - last[1]);
        }
        self.last_base = Some(s.base_pose);
        m.max_cube_lift_m = m.max_cube_lift_m.max((s.cube.z - self.cube_start_z) as f64);
        if s.holding && !self.was_holding {
            m.grasps += 1;
        }
        if !s.holding && self.was_holding {
            m.releases += 1;
        }
        self.was_holding = s.holding;
        m.cube_final = [s.cube.x as f64, s.cube.y as f64, s.cube.z as f64];
        if holds && !m.success {
            m.success = true;
            m.success_time_s = Some(s.time_s);
        }
        m.timed_out = !m.success && s.time_s >= self.spec.task.time_limit_s();
    }

    pub fn metrics(&self) -> &EpisodeMetrics {
        &self.metrics
    }

    /// The episode is over: success, or out of time.
    pub fn done(&self) -> bool {
        self.metrics.success || self.metrics.timed_out
    }
}
