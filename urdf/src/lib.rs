//! The robot model: our hand-written URDF of a Kinova Gen3 7-DoF with a Robotiq 2F-85 on a holonomic base
//! (TidyBot++ class), and its loading into `k` kinematic chains.
//!
//! `k` 0.32 brings its own nalgebra (0.30). Everything that touches those types stays in [`kinematics`]; the rest
//! of the workspace sees plain arrays ([`Pose`]) or goes through that module.

pub mod kinematics;
/// The URDF parser the model is read with (its types appear in [`RobotModel::urdf`]).
pub use urdf_rs;
mod model;
mod posed;

pub use kinematics::{ArmKinematics, Pose};
pub use model::{links, ArmFrame, ModelError, RobotModel, ARM_JOINTS, BASE_JOINTS};
pub use posed::{PosedRobot, TreeLink};

/// The URDF text, embedded so every binary carries the same model.
pub const TIDYBOT_URDF: &str = include_str!("../robots/tidybot_gen3_2f85.urdf");

/// Where the URDF lives in the source tree (for tools such as the rerun URDF importer).
pub fn urdf_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/tidybot_gen3_2f85.urdf")
}
